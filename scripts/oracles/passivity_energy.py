"""Independent check of tonus's passivity observer (runtime/controller/src/passivity.rs).

Reads a tonus recording with the official `mcap` reader and prints, as one
JSON object, for joint 0:

- `omega2_integral`: the integral of the recorded joint velocity squared over
  the recorded states, by scipy's trapezoid rule on their device times
  (rad^2/s), so that a damper of damping b gives the person -b times it;
- `rendered_energy_j`: the energy what was rendered gave the person, from the
  recorded behaviour effort and the damping the controller says it added,
  (tau_b - alpha * omega) * omega summed over the commands' periods (J);
- `max_added_damping`: the largest damping a command says was added.

    passivity_energy.py FILE.mcap
"""

import pins

pins.require("mcap", "zstandard", "lz4", "numpy", "scipy")

import json
import sys

import numpy as np
from mcap.reader import make_reader
from scipy.integrate import trapezoid


def main(path):
    states, references, commands = {}, {}, []
    with open(path, "rb") as f:
        for _, channel, message in make_reader(f).iter_messages(log_time_order=False):
            body = json.loads(message.data)
            if channel.topic == "/state":
                states[body["seq"]] = body
            elif channel.topic == "/reference":
                references[body["seq"]] = body
            elif channel.topic == "/command":
                commands.append(body)
    seqs = sorted(states)
    t = np.array([states[k]["time_s"] for k in seqs])
    w = np.array([states[k]["velocity"][0] for k in seqs])
    dt = float(np.median(np.diff(t)))
    rendered = 0.0
    largest = 0.0
    for c in commands:
        s, r = states.get(c["state_seq"]), references.get(c["ref_seq"])
        if s is None or r is None:
            continue
        omega = s["velocity"][0]
        alpha = c["added_damping"][0]
        largest = max(largest, alpha)
        rendered += (r["effort"][0] - alpha * omega) * omega * dt
    print(json.dumps({
        "omega2_integral": float(trapezoid(w * w, t)),
        "rendered_energy_j": rendered,
        "max_added_damping": largest,
        "states": len(seqs),
        "commands": len(commands),
    }))


if __name__ == "__main__":
    main(sys.argv[1])
