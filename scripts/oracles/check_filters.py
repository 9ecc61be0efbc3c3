"""Independent check of tonus's discretized filters and disturbance observer.

Reads a JSON file written by runtime/control/tests/oracle.rs: for every filter
its continuous transfer function, the discretization method, and the discrete
frequency response tonus computed; for the observer loop, the responses tonus
measured by simulation. Recomputes them with scipy (cont2discrete, bilinear,
freqz) and python-control (loop algebra), and fails if any differs by more than
1e-8 (relative complex error) up to 50 Hz: the two discretize the same
equations, so they agree to rounding (about 1e-10), and a wrong coefficient
shows at once.
"""

import pins

pins.require("numpy", "scipy", "control")

import json
import sys

TOLERANCE = 1e-8

import control
import numpy as np
from scipy import linalg, signal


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
        if err.max() > TOLERANCE:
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
        if err.max() > TOLERANCE:
            failures.append(name)
    # The differentiators: x'' = w^2 (u - x) - 2 zeta w x' with the measurement
    # extrapolated over each period from its last two samples,
    # u(tau) = u_k + (u_k - u_{k-1}) tau / dt. Discretized here with scipy's
    # matrix exponential of the system augmented by the input and its slope;
    # the velocity at sample k is the state before that sample's update.
    differentiators = data["differentiators"]
    if not differentiators:
        print("FAILED: the file lists no differentiator to check")
        sys.exit(1)
    for d in differentiators:
        w = 2 * np.pi * d["cutoff_hz"]
        z = d["zeta"]
        a = np.array([[0, 1, 0, 0], [-w * w, -2 * z * w, w * w, 0], [0, 0, 0, 1], [0, 0, 0, 0]], float)
        e = linalg.expm(a * dt)
        phi, g0, g1 = e[:2, :2], e[:2, 2], e[:2, 3]
        ref = []
        for fq in freqs:
            zz = np.exp(2j * np.pi * fq * dt)
            x = np.linalg.solve(zz * np.eye(2) - phi, g0 + g1 * (1 - 1 / zz) / dt)
            ref.append(x[1])
        ref = np.array(ref)
        ours = np.array([complex(re, im) for re, im in d["velocity"]])
        err = rel_err(ours, ref)
        name = f"d/dt {d['cutoff_hz']:g} Hz"
        print(f"{name:>14} (causal first-order hold): worst relative error {err.max():.2e} up to {freqs.max():.0f} Hz")
        if err.max() > TOLERANCE:
            failures.append(name)
    if failures:
        print("FAILED:", ", ".join(failures))
        sys.exit(1)
    print(f"all within {TOLERANCE:g}")


if __name__ == "__main__":
    main(sys.argv[1])
