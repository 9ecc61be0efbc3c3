"""Independent check of tonus's discretized filters and disturbance observer.

Reads a JSON file written by runtime/control/tests/oracle.rs: for every filter
its continuous transfer function, the discretization method, and the discrete
frequency response tonus computed; for the observer loop, the responses tonus
measured by simulation. Recomputes them with scipy (cont2discrete, bilinear,
freqz) and python-control (loop algebra), and fails if any differs by more than
1 % (relative complex error) up to 50 Hz.
"""

import json
import sys

import control
import numpy as np
from scipy import signal


def discretize(f, dt):
    num, den = f["num"], f["den"]
    if f["method"] == "zoh":
        b, a, _ = signal.cont2discrete((num, den), dt, method="zoh")
        b = np.atleast_1d(np.squeeze(b))
    elif f["method"] == "tustin":
        w = 2 * np.pi * f["warp_hz"]
        # Pre-warped Tustin is the bilinear map at an effective rate.
        fs_eff = w / (2 * np.tan(w * dt / 2))
        b, a = signal.bilinear(num, den, fs=fs_eff)
    else:
        raise ValueError(f["method"])
    return np.asarray(b, float), np.asarray(a, float)


def rel_err(ours, ref):
    return np.abs(ours - ref) / np.maximum(np.abs(ref), 1e-12)


def main(path):
    data = json.load(open(path))
    dt = data["dt"]
    freqs = np.asarray(data["freqs_hz"])
    failures = []
    tfs = {}
    for f in data["filters"]:
        b, a = discretize(f, dt)
        tfs[f["name"]] = control.tf(b, a, dt)
        _, ref = signal.freqz(b, a, worN=freqs, fs=1 / dt)
        ours = np.array([complex(re, im) for re, im in f["response"]])
        err = rel_err(ours, ref)
        print(f"{f['name']:>10} ({f['method']}): worst relative error {err.max():.2e} up to {freqs.max():.0f} Hz")
        if err.max() > 0.01:
            failures.append(f["name"])
    # The observer loop on the nominal plant: y/u_ref = P / (1 - Q + PinvQ P),
    # y/d = P (1 - Q) / (1 - Q + PinvQ P), with Q strictly proper (past u only).
    # Each factor is evaluated on the unit circle by python-control and the
    # loop combined point by point: multiplying the polynomials out first loses
    # digits near the lightly damped poles.
    def at(name):
        return np.array([complex(control.evalfr(tfs[name], np.exp(2j * np.pi * fq * dt))) for fq in freqs])

    P, Q, PQ = at("pn"), at("q"), at("pinv_q")
    den = 1 - Q + PQ * P
    loops = {"u_to_y": P / den, "d_to_y": P * (1 - Q) / den}
    for name, ref in loops.items():
        ours = np.array([complex(re, im) for re, im in data["loops"][name]])
        err = rel_err(ours, ref)
        worst = int(err.argmax())
        print(f"{name:>10} (loop): worst relative error {err.max():.2e} at {freqs[worst]:.1f} Hz (|H| {abs(ref[worst]):.3g})")
        if err.max() > 0.01:
            failures.append(name)
    if failures:
        print("FAILED:", ", ".join(failures))
        sys.exit(1)
    print("all within 1 %")


if __name__ == "__main__":
    main(sys.argv[1])
