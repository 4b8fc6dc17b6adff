"""Example sweep: how the hovercraft's tracking error grows with link loss and delay.

    python scenarios/sweeps/sweep_loss_delay.py [--out runs/sweep-loss-delay] [-j 2]

Each case is the base scenario (loss_delay_base.toml) with the same Bernoulli loss on both
directions and the delay on the sample path, run in lockstep as its own run (its own
controller process and log). Prints the position RMSE table and writes sweep.json.
"""

from __future__ import annotations

import argparse
import json
import sys
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

HERE = Path(__file__).resolve().parent
LOSSES = (0.0, 0.1, 0.2, 0.3, 0.4)
DELAYS_MS = (0.0, 100.0, 200.0, 300.0, 400.0)


def case_text(loss: float, delay_ms: float) -> str:
    base = (HERE / "loss_delay_base.toml").read_text()
    base = base.replace('binding = "../../fmus', f'binding = "{HERE.parents[1]}/fmus')
    return base.replace("[failsafe]", f"""[link.impair.to_controller]
delay_ms = {delay_ms}
loss = {loss}

[link.impair.to_plant]
loss = {loss}

[failsafe]""")


def run_case(args: tuple[float, float, Path]) -> dict:
    from testbench.config import load_scenario
    from testbench.run import run_scenario

    loss, delay_ms, out = args
    case = out / f"loss{loss:g}_delay{delay_ms:g}"
    case.mkdir(parents=True, exist_ok=True)
    (case / "scenario.toml").write_text(case_text(loss, delay_ms))
    result = run_scenario(load_scenario(case / "scenario.toml"), case,
                          say=lambda *_: None).result
    m = result["metrics"]
    return {"loss": loss, "delay_ms": delay_ms, "verdict": result["verdict"],
            "rmse_pos_m": m.get("tracking", {}).get("rmse_pos_m"),
            "deadline_miss_ratio": m.get("timing", {}).get("deadline_miss_ratio"),
            "latency_ms_p50": m.get("timing", {}).get("latency_ms", {}).get("p50")}


def table(rows: list[dict]) -> str:
    by = {(r["loss"], r["delay_ms"]): r for r in rows}
    head = "  loss \\ delay " + "".join(f"{d:>9g} ms" for d in DELAYS_MS)
    lines = ["  position RMSE (m)", head]
    for p in LOSSES:
        cells = "".join(f"{by[(p, d)]['rmse_pos_m']:12.3f}" for d in DELAYS_MS)
        lines.append(f"  {p:>12.0%} {cells}")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default="runs/sweep-loss-delay")
    ap.add_argument("-j", type=int, default=2, help="parallel runs (lockstep fills cores)")
    args = ap.parse_args(argv)
    out = Path(args.out).resolve()
    jobs = [(p, d, out) for p in LOSSES for d in DELAYS_MS]
    with ProcessPoolExecutor(max_workers=args.j) as pool:
        rows = list(pool.map(run_case, jobs))
    print(table(rows))
    (out / "sweep.json").write_text(json.dumps(rows, indent=2) + "\n")
    print(f"  results: {out / 'sweep.json'}")
    return 0


if __name__ == "__main__":
    sys.path.insert(0, str(HERE.parents[1]))
    sys.exit(main())
