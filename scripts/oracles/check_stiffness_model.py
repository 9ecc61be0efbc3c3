"""Independent check of the linear stiffness model `tonus bench mr-sea` prints.

Reads the bench's JSON (argument 1). For every k_V it rebuilds the paper's
linear model with python-control, from the paper's numbers alone (k_S =
3.85 N/mm; k_pf on the line through 0.08 m/(s·N) at 0.1 k_S and 0.04 at
0.9 k_S, floored at 0.01; the compensated loop a first-order low-pass at
15 Hz or 3.5 Hz):

    K_V(s) = k_S (s (tau s + 1) + k_pf k_V) / (s (tau s + 1) + k_pf k_S)

and finds, on a fine grid from 0.2 to 200 Hz, the first frequency where
|K_V| / k_V leaves +-3 dB. Fails if the bench's figure differs by more than
0.5 %, or if one finds a crossing and the other none.
"""

import pins

pins.require("numpy", "control")

import json
import sys

import control
import numpy as np

KS = 3850.0
LOOPS = {"loop_low_speed": 15.0, "loop_high_speed": 3.5}


def kpf(r):
    return max(0.01, 0.08 + (0.04 - 0.08) * (r - 0.1) / 0.8)


def crossing(kv, gain, loop_hz):
    tau = 1.0 / (2 * np.pi * loop_hz)
    s = control.tf("s")
    k = KS * (s * (tau * s + 1) + gain * kv) / (s * (tau * s + 1) + gain * KS)
    f = np.geomspace(0.2, 200.0, 200_000)
    mag = np.abs(k(2j * np.pi * f))
    out = np.abs(20 * np.log10(mag / kv)) > 3.0
    return float(f[np.argmax(out)]) if out.any() else None


def main():
    bench = json.load(open(sys.argv[1]))
    bad = []
    for row in bench["stiffness"]:
        r = row["kv_over_ks"]
        for key, loop_hz in LOOPS.items():
            ours = row["linear_model_bandwidth_hz"][key]
            theirs = crossing(r * KS, kpf(r), loop_hz)
            agree = (ours is None and theirs is None) or (
                ours is not None and theirs is not None and abs(ours / theirs - 1) < 0.005
            )
            print(f"k_V {r} k_S, {key} ({loop_hz} Hz): tonus {ours}, python-control {theirs}")
            if not agree:
                bad.append((r, key, ours, theirs))
    if bad:
        print("disagreements:", bad)
        sys.exit(1)
    print("the linear stiffness model agrees with python-control")


main()
