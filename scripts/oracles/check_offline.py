"""Independent check of tonus's offline filters and rank-sum test.

Reads a JSON file written by devices/elbow-pendulum/tests/oracle.rs: a signal,
tonus's Butterworth coefficients and forward-backward filtered outputs (Sec.
II-G's 4 Hz and 0.1 Hz low-passes), and rank-sum statistics for pairs of
samples. Recomputes them with scipy.signal.butter / filtfilt and
scipy.stats.ranksums; fails if any differs (filters by more than 1e-9 of the
signal's range, 1e-6 for the 0.1 Hz one, z by more than 1e-9, p by more than
1e-9 relative).
"""

import pins

pins.require("numpy", "scipy")

import json
import sys

import numpy as np
from scipy import signal, stats


def main(path):
    with open(path) as f:
        d = json.load(f)
    x = np.array(d["x"])
    fs = d["fs_hz"]
    scale = np.ptp(x)
    failures = []
    for filt in d["filters"]:
        b, a = signal.butter(filt["order"], filt["cutoff_hz"], fs=fs)
        for name, ours, theirs in [("b", filt["b"], b), ("a", filt["a"], a)]:
            err = np.max(np.abs(np.array(ours) - theirs) / np.maximum(np.abs(theirs), 1e-300))
            print(f"{filt['cutoff_hz']} Hz {name}: relative difference {err:.2e}")
            if err > 1e-9:
                failures.append(f"{filt['cutoff_hz']} Hz {name} differs by {err:.2e}")
        y = signal.filtfilt(b, a, x)
        err = np.max(np.abs(np.array(filt["y"]) - y)) / scale
        # In transfer-function form a 0.1 Hz filter at 1 kHz has its poles
        # within 1e-3 of the unit circle: both implementations round off at
        # about 1e-7 of the range there.
        tol = 1e-9 if filt["cutoff_hz"] >= 1.0 else 1e-6
        print(f"{filt['cutoff_hz']} Hz filtfilt: largest difference {err:.2e} of the range (tolerance {tol:.0e})")
        if err > tol:
            failures.append(f"{filt['cutoff_hz']} Hz filtfilt differs by {err:.2e}")
    for t in d["ranksums"]:
        r = stats.ranksums(t["x"], t["y"])
        dz = abs(r.statistic - t["z"])
        dp = abs(r.pvalue - t["p"]) / max(r.pvalue, 1e-300)
        print(f"ranksums n={len(t['x'])},{len(t['y'])}: z {t['z']:.6f} vs {r.statistic:.6f}, p {t['p']:.3e} vs {r.pvalue:.3e}")
        if dz > 1e-9 or dp > 1e-9:
            failures.append(f"ranksums differs: z {dz:.2e}, p {dp:.2e}")
    if failures:
        print("scipy disagrees:\n  " + "\n  ".join(failures))
        sys.exit(1)
    print("tonus's filters and rank-sum test match scipy's")


if __name__ == "__main__":
    main(sys.argv[1])
