"""A controller process for the tests: CanControllerEndpoint with a trivial step function.

Usage: python -m tests.can_loop.endpoint_node ADDRESS BINDING. Thrust i = 10 i + x (N),
telemetry solve_ms 1.5, status 0, iters 3, reference (x + 1, y + 2, z + 3, psi + 0.5).
On exit it prints one JSON line with what it saw (answered, duplicates, statuses, rejected,
poweroff), so the tests check the controller's side too.
"""

from __future__ import annotations

import json
import sys

from hil.transports.can.endpoint import CanControllerEndpoint


def step(t: float, s: dict[str, float]):
    command = {f"thrust_{i}": 10.0 * i + s["x"] for i in range(1, 7)}
    telemetry = {"solve_ms": 1.5, "status": 0, "iters": 3, "ref_x": s["x"] + 1.0,
                 "ref_y": s["y"] + 2.0, "ref_z": s["z"] + 3.0, "ref_psi": s["psi"] + 0.5}
    return command, telemetry


def main() -> int:
    endpoint = CanControllerEndpoint(sys.argv[1], sys.argv[2], idle_timeout=10.0)
    code = endpoint.serve(step)
    print(json.dumps({"answered": endpoint.samples_answered, "duplicates": endpoint.duplicates,
                      "statuses": sorted(endpoint.status), "poweroff": endpoint.poweroff,
                      "rejected": dict(endpoint.link.rejections.counts)
                      | dict(endpoint.proto.codec.rejections.counts)}), flush=True)
    return code


if __name__ == "__main__":
    sys.exit(main())
