"""Independent check of tonus's Welch estimates (runtime/control/src/spectral.rs).

Reads a JSON file written by tests/mr_sea.rs: the path of a recorded trace
(CSV), the two columns, the sampling rate, the segment length, and the spectra
tonus computed from them. Reads the CSV itself, recomputes the spectra with
scipy.signal.welch / csd / coherence (Hann window, 50 % overlap, constant
detrending, one-sided density), and fails if any differs: spectra by more than
1e-9 of their peak, coherence by more than 1e-9 where the input has power.
"""

import pins

pins.require("numpy", "scipy")

import json
import sys

import numpy as np
from scipy import signal


def main(path):
    with open(path) as f:
        d = json.load(f)
    data = np.genfromtxt(d["csv"], delimiter=",", names=True)
    skip = d["skip"]
    x = data[d["x"]][skip:]
    y = data[d["y"]][skip:]
    fs, n = d["fs_hz"], d["nperseg"]
    kw = dict(fs=fs, window="hann", nperseg=n, noverlap=n // 2, detrend="constant", scaling="density")
    f, pxx = signal.welch(x, **kw)
    _, pyy = signal.welch(y, **kw)
    _, pxy = signal.csd(x, y, **kw)
    _, coh = signal.coherence(x, y, **{k: v for k, v in kw.items() if k != "scaling"})

    ours = {
        "freqs_hz": np.array(d["freqs_hz"]),
        "pxx": np.array(d["pxx"]),
        "pyy": np.array(d["pyy"]),
        "pxy": np.array(d["pxy_re"]) + 1j * np.array(d["pxy_im"]),
        "coherence": np.array(d["coherence"]),
    }
    theirs = {"freqs_hz": f, "pxx": pxx, "pyy": pyy, "pxy": pxy, "coherence": coh}
    failures = []
    for key in ["freqs_hz", "pxx", "pyy", "pxy"]:
        a, b = ours[key], theirs[key]
        if a.shape != b.shape:
            failures.append(f"{key}: {a.shape} bins against scipy's {b.shape}")
            continue
        err = np.max(np.abs(a - b)) / np.max(np.abs(b))
        print(f"{key}: {len(a)} bins, largest difference {err:.2e} of the peak")
        if err > 1e-9:
            failures.append(f"{key}: differs by {err:.2e} of the peak")
    powered = pxx > 1e-12 * pxx.max()
    err = np.max(np.abs(ours["coherence"][powered] - coh[powered]))
    print(f"coherence: {powered.sum()} bins with power, largest difference {err:.2e}")
    if err > 1e-9:
        failures.append(f"coherence differs by {err:.2e}")
    if failures:
        print("scipy disagrees:\n  " + "\n  ".join(failures))
        sys.exit(1)
    print("tonus's Welch estimates match scipy's")


if __name__ == "__main__":
    main(sys.argv[1])
