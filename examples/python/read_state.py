"""Reads a running trainer's state and command live, from Python.

    python examples/python/read_state.py TRAINER [--namespace BASE] [--count N]

Prints one JSON line per new state seen (sequence number, device time, first
joint's position and velocity, the desired and estimated user torque of the
newest command computed from it or an earlier state), N lines in all. Start a
session first, for example `target/release/tonus run`, whose trainer is
`elbow-1`; the script waits up to --timeout seconds for the trainer to come up
and for its first command (states before it are not printed: the command is
what the lines are for).
"""

import argparse
import json
import sys
import time

import tonus_payloads as tp


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("trainer")
    ap.add_argument("--namespace", default="tonus")
    ap.add_argument("--count", type=int, default=20)
    ap.add_argument("--timeout", type=float, default=10.0)
    args = ap.parse_args()

    deadline = time.monotonic() + args.timeout
    node = tp.open_trainer(args.trainer, args.namespace)
    # A session just started may not have created its topics yet. The
    # trainer's driver says where its values are (its group's leader, its
    # slot); the group's samples are in the leader's namespace.
    while True:
        try:
            seat_sub = tp.subscriber(node, tp.SEAT, tp.Seat)
            seat = None
            while seat is None:
                seat = tp.latest(seat_sub)
                if seat is None:
                    if time.monotonic() > deadline:
                        raise TimeoutError("no seat from its driver")
                    time.sleep(0.01)
            leader = tp.open_trainer(seat.leader.decode(), args.namespace)
            state_sub = tp.group_subscriber(leader, tp.STATE, tp.DeviceState, seat.size)
            command_sub = tp.group_subscriber(leader, tp.COMMAND, tp.MotorCommand, seat.size)
            break
        except Exception as e:  # iceoryx2 says DoesNotExist until the roles are up
            if time.monotonic() > deadline:
                sys.exit(
                    f"trainer {args.trainer} (namespace {args.namespace}) did not come up "
                    f"within {args.timeout} s: {e!r}"
                )
            time.sleep(0.05)
    command = None
    seen = 0
    last_seq = None
    while seen < args.count:
        if time.monotonic() > deadline:
            sys.exit(f"only {seen} of {args.count} states within {args.timeout} s")
        c = tp.latest_slot(command_sub, seat.slot)
        if c is not None:
            command = c
        s = tp.latest_slot(state_sub, seat.slot)
        if s is None or s.seq == last_seq or command is None:
            time.sleep(0.01)
            continue
        last_seq = s.seq
        seen += 1
        print(
            json.dumps(
                {
                    "seq": s.seq,
                    "time_s": s.time_ns * 1e-9,
                    "joints": s.joints,
                    "driver_state": s.driver_state,
                    "position": s.position[0],
                    "velocity": s.velocity[0],
                    "desired_effort": command.desired_effort[0],
                    "estimated_effort": command.estimated_effort[0],
                    "command_state_seq": command.state_seq,
                }
            ),
            flush=True,
        )
        time.sleep(0.01)


if __name__ == "__main__":
    main()
