"""``iacli simulate``: logs of a robot from the box with known injected collisions."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Any

import typer

from iacli.cli.exits import handle_errors
from iacli.cli.options import ConfigArg, TrueParamsMode, VerboseOpt, choices, set_verbosity

app = typer.Typer()


@app.command()
@handle_errors
def simulate(
    config: ConfigArg,
    out: Annotated[Path, typer.Option("--out", "-o", metavar="DIR",
                                      help="Directory for the logs and ground_truth.json.")],
    duration: Annotated[float, typer.Option(min=0.5, help="Log length, s.")] = 10.0,
    seed: Annotated[int, typer.Option(help="Seeds the robot, motion, noise.")] = 0,
    params: Annotated[str, typer.Option(
        metavar=choices(TrueParamsMode),
        help="True parameters: random (inside the box), vertex (a box corner) or "
        "nominal.")] = TrueParamsMode.random.value,
    formats: Annotated[str, typer.Option(
        help="Comma-separated: csv, ros1 (.bag), ros2-mcap, ros2-sqlite3 (rosbag2 "
        "directories), mcap.")] = "csv",
    torque: Annotated[float, typer.Option(
        help="Peak external torque of the injected collisions, N·m.")] = 25.0,
    robot_seed: Annotated[int | None, typer.Option(
        "--robot-seed", help="Seeds the true parameters alone (default: --seed): the same "
        "robot with other motions, e.g. logs to calibrate on.", show_default=False)] = None,
    verbose: VerboseOpt = False,
) -> None:
    """Simulate logs with known collisions: a robot whose true parameters lie in the box
    tracks a random motion under a computed-torque controller at 2 ms with bounded noise.

    Writes <out>/free.* (free motion), <out>/collision.* (a short hit at 20 % and a slow
    push over 60-80 % of the log on the middle two joints; same robot, motion and noise)
    and ground_truth.json (true parameters, collisions, self-checks and the envelope check
    of the written numbers). Exit codes: 0 success, 2 bad input.
    """
    set_verbosity(verbose)
    from iacli.app.samples import write_sample_set
    from iacli.config import load_config
    from iacli.errors import UsageError
    from iacli.io.guard import refuse_overwrite
    from iacli.simulation import default_collisions

    if params not in {m.value for m in TrueParamsMode}:
        raise UsageError(f"--params: expected random, vertex or nominal, got {params!r}")
    cfg = load_config(config)
    refuse_overwrite("--out", out, (config, cfg.robot.urdf))
    fmts = [f.strip() for f in formats.split(",") if f.strip()]
    t0 = 1.0
    truth: Any = params
    if robot_seed is not None:
        import numpy as np

        from iacli.simulation import draw_true_params

        truth = draw_true_params(cfg, params,  # type: ignore[arg-type]
                                 rng=np.random.default_rng(robot_seed))
    doc = write_sample_set(cfg, out, [("free", []), ("collision",
                                                     default_collisions(cfg, duration, t0,
                                                                        torque))],
                           formats=fmts, seed=seed, t0=t0, duration=duration,
                           true_params=truth)
    for entry in doc["logs"].values():
        exits = entry["envelope_check"]["exact"]["exits"]
        det = ", ".join(f"{e['kind']} at {e['t_start']:.3f} s: "
                        + ("not visible" if e["delay"] is None else
                           f"leaves the envelope after {1e3 * e['delay']:.0f} ms")
                        for e in exits) or "free motion"
        alarms = entry["envelope_check"]["exact"]["false_alarms"]
        det += (f", {alarms} free-motion sample(s) OUTSIDE the envelope" if alarms
                else (", inside the envelope" if not exits else ""))
        typer.echo(f"{out / entry['files'][0]}: {det}")
