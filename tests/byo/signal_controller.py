"""A small controller for plants whose signals have no vehicle names (`h`, `x1`,
`temperature`): proportional-integral loops on whatever the binding names, over hil's MAVLink
endpoint. Used by tests/byo/test_any_signal.py through `hilbench run`.

    python -m tests.byo.signal_controller --link ... --binding ... --period ...
"""

from __future__ import annotations

import argparse
import sys

from hil.transports.mavlink.endpoint import ControllerEndpoint

SETPOINTS = {"temperature": 40.0, "h": 1.0}
GAINS = {"temperature": (20.0, 4.0), "h": (2.0, 1.0)}
ACTUATOR = {"temperature": "heater", "h": "q_in"}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--link", required=True)
    ap.add_argument("--binding", required=True)
    ap.add_argument("--period", type=float, default=0.1)
    args = ap.parse_args(argv)
    endpoint = ControllerEndpoint(args.link, args.binding, idle_timeout=30.0)
    integral = dict.fromkeys(SETPOINTS, 0.0)

    def step(t: float, signals: dict[str, float]) -> tuple[dict, dict]:
        command, telemetry = {}, {"x1_seen": signals["x1"]}
        for name, target in SETPOINTS.items():
            err = target - signals[name]
            integral[name] += err * args.period
            kp, ki = GAINS[name]
            command[ACTUATOR[name]] = kp * err + ki * integral[name]
            telemetry[f"e_{name[:6]}"] = err
        return command, telemetry

    return endpoint.serve(step)


if __name__ == "__main__":
    sys.exit(main())
