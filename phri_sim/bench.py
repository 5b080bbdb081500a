"""Speed benchmark: ``python -m phri_sim.bench``.

Prints what each layer of the 500 Hz loop costs on one core, and the real-time factor (simulated seconds per
wall-clock second). Run it on an otherwise idle machine and compare ratios measured in the same run; absolute
timings on shared machines are noisy. Not a test: nothing here passes or fails.
"""

from __future__ import annotations

import math
import os
import sys
import time
from collections.abc import Callable

import mujoco
import numpy as np

from phri_sim._cli import OneLineParser
from phri_sim.errors import PhriSimError
from phri_sim.scene import SceneConditions, build_model
from phri_sim.testbed import CONTROL_PERIOD_S, Testbed, TestbedConfig

__all__ = ["main"]


def _pin_to_one_core() -> str:
    try:
        cpu = min(os.sched_getaffinity(0))
        os.sched_setaffinity(0, {cpu})
        return f"pinned to CPU {cpu}"
    except (AttributeError, OSError):
        return "not pinned (no sched_setaffinity)"


def _best_of(fn: Callable[[], int], repeats: int) -> float:
    """Best wall time per unit of work over ``repeats`` runs; ``fn`` returns the units it did."""
    best = float("inf")
    for _ in range(repeats):
        start = time.perf_counter()
        units = fn()
        best = min(best, (time.perf_counter() - start) / units)
    return best


def bench_physics(steps: int, repeats: int) -> tuple[float, int]:
    """Seconds per raw ``mj_step`` of the spring scene (servos holding home) and substeps per control period."""
    model = build_model(SceneConditions())
    data = mujoco.MjData(model)
    mujoco.mj_resetDataKeyframe(model, data, model.key("home").id)

    def work() -> int:
        for _ in range(steps):
            mujoco.mj_step(model, data)
        return steps

    work()
    return _best_of(work, repeats), round(CONTROL_PERIOD_S / model.opt.timestep)


def bench_scripted_loop(steps: int, repeats: int) -> float:
    """Seconds per full control step (sensing, admittance, IK, safety, recording, physics) with a scripted force."""
    times = []
    for r in range(repeats):
        testbed = Testbed(TestbedConfig(scene=SceneConditions(lp_m=0.28)), np.random.default_rng(r))
        forces = np.zeros((steps, 3))
        t = np.arange(steps) * CONTROL_PERIOD_S
        forces[:, 0] = 4.0 * np.sin(2 * np.pi * 0.25 * t)  # back and forth, stays in free space
        forces[:, 1] = 2.0 * np.sin(2 * np.pi * 0.5 * t)
        start = time.perf_counter()
        for k in range(steps):
            testbed.step(forces[k])
        times.append((time.perf_counter() - start) / steps)
        if testbed.stop_reason:
            raise PhriSimError(f"benchmark trial stopped: {testbed.stop_reason.describe()}")
    return min(times)


def _online_models(models: str | None):
    """The models of ``models``, else the trained ones if there are some, else untrained networks of the same
    architectures (same arithmetic); with the source in words."""
    from pathlib import Path

    from phri_sim.online import OnlineModels

    if models is not None:
        # The folder asked for or an error with the reason, never a fallback to other models.
        return OnlineModels.load(models), models
    for folder in ("runs/A/models", "runs/A-quick/models"):
        if (Path(folder) / "detector.json").is_file():
            return OnlineModels.load(folder), folder
    import tempfile

    import torch

    from phri_sim.learning.artifacts import save_model
    from phri_sim.learning.features import DETECTOR_WINDOW, ESTIMATOR_WINDOW, Normalizer
    from phri_sim.learning.nets import architecture, build_network
    from phri_sim.metrics import SUBTASK_NAMES

    torch.manual_seed(0)
    with tempfile.TemporaryDirectory(prefix="phri_sim_bench_") as folder:  # loaded into memory, then removed
        for name, task, window, kind, outputs, target in (
            ("detector", "subtask", DETECTOR_WINDOW, "lstm", 4, "phase"),
            ("estimator", "progress", ESTIMATOR_WINDOW, "cnn", 1, "lambda"),
        ):
            arch = architecture(kind, len(window.features), outputs, window.steps)
            norm = Normalizer((0.0,) * len(window.features), (1.0,) * len(window.features))
            save_model(
                folder,
                name,
                build_network(arch),
                task=task,
                target=target,
                window=window,
                normalizer=norm,
                arch=arch,
                classes=list(SUBTASK_NAMES) if task == "subtask" else None,
            )
        return OnlineModels.load(folder), "untrained networks of the deployed architectures"


def bench_online(loaded, source: str, repeats: int) -> dict:
    """The C3 loop of Experiment B: a full trial with the virtual subject and both models online (``loaded``, the
    :class:`~phri_sim.online.OnlineModels` from ``source``)."""
    import numpy as np

    from phri_sim.experiments import load_experiment
    from phri_sim.online import OnlineConfig, OnlinePolicy
    from phri_sim.subjects import load_subjects
    from phri_sim.trial import run_trial

    spec = next(s for s in load_experiment("B").trials(0) if s.controller == "C3")
    subject = load_subjects()[spec.subject]
    out = {"models": source}
    for label, config in (
        ("C3 loop", OnlineConfig()),
        ("C3 loop, estimator at every step too", OnlineConfig(always_estimate=True)),
        ("C3 loop, torch inference", OnlineConfig(backend="torch")),
    ):
        best = None
        for _ in range(repeats if "torch" not in label else 1):
            policy = OnlinePolicy("C3", loaded, config)
            start = time.perf_counter()
            result = run_trial(spec, subject, policy)
            wall = time.perf_counter() - start
            info = policy.trial_info()
            rtf = result.summary["duration_s"] / wall
            if best is None or rtf > best[0]:
                best = (rtf, info["detector_us"], info["estimator_us"], result.summary["duration_s"])
        out[label] = best
    # Single-window latency of each model, numba and torch.
    det_w = np.random.default_rng(0).normal(size=(63, 3)).astype(np.float32)
    est_w = np.random.default_rng(1).normal(size=(125, 2)).astype(np.float32)
    policy = OnlinePolicy("C3", loaded)
    torch_policy = OnlinePolicy("C3", loaded, OnlineConfig(backend="torch"))
    for name, fn, w in (
        ("detector (LSTM), numba", policy._run_detector, det_w),
        ("estimator (CNN), numba", policy._run_estimator, est_w),
        ("detector (LSTM), torch", torch_policy._run_detector, det_w),
        ("estimator (CNN), torch", torch_policy._run_estimator, est_w),
    ):
        fn(w)
        out[name] = _best_of(lambda fn=fn, w=w: [fn(w) for _ in range(500)] and 500, repeats)
    return out


MAX_SECONDS = 600.0
"""The longest ``--seconds`` accepted (simulated seconds per measurement)."""


def main(argv: list[str] | None = None) -> int:
    parser = OneLineParser(prog="python -m phri_sim.bench", description=__doc__.splitlines()[0])
    parser.add_argument(
        "--seconds",
        type=float,
        default=10.0,
        help=f"simulated seconds per measurement, at most {MAX_SECONDS:g} (default 10)",
    )
    parser.add_argument("--repeats", type=int, default=3, help="repetitions; the best is reported (default 3)")
    parser.add_argument(
        "--models",
        type=str,
        default=None,
        help="trained models for the online loop (default runs/A/models, runs/A-quick/models, else untrained networks)",
    )
    parser.add_argument("--skip-online", action="store_true", help="only the physics and scripted-force loop")
    args = parser.parse_args(argv)
    if not (math.isfinite(args.seconds) and 0 < args.seconds <= MAX_SECONDS):
        parser.error(f"--seconds must be positive and at most {MAX_SECONDS:g}, not {args.seconds:g}")
    if not 1 <= args.repeats <= 100:
        parser.error("--repeats must be in [1, 100]")
    if args.skip_online and args.models is not None:
        parser.error("--models is for the online loop, which --skip-online leaves out")
    try:
        return _bench(args)
    except PhriSimError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130


def _bench(args) -> int:
    # The models first: a bad --models fails at once, not after the physics benchmark.
    online_models = None if args.skip_online else _online_models(args.models)
    steps = max(1, round(args.seconds / CONTROL_PERIOD_S))
    pinned = _pin_to_one_core()
    # Compile the numba kernels before timing.
    bench_scripted_loop(10, 1)

    physics_s, substeps = bench_physics(steps, args.repeats)
    physics_per_control = physics_s * substeps
    loop_s = bench_scripted_loop(steps, args.repeats)
    print(f"phri_sim benchmark ({pinned}; {args.seconds:g} s simulated, best of {args.repeats})")
    print(
        f"  raw mj_step, spring scene        {physics_s * 1e6:8.2f} us per physics step "
        f"({substeps} per 2 ms control step: {physics_per_control * 1e6:.2f} us)"
    )
    print(f"  control step, scripted force     {loop_s * 1e6:8.2f} us")
    print(f"  ratio control step / physics     {loop_s / physics_per_control:8.2f}")
    print(f"  real-time factor, physics alone  {CONTROL_PERIOD_S / physics_per_control:8.1f} x")
    print(f"  real-time factor, scripted loop  {CONTROL_PERIOD_S / loop_s:8.1f} x   (target >= 50 x)")
    sys.stdout.flush()
    if online_models is not None:
        online = bench_online(*online_models, args.repeats)
        print(f"online pipeline (Experiment B trial, virtual subject; models: {online['models']})")
        for key in (
            "detector (LSTM), numba",
            "estimator (CNN), numba",
            "detector (LSTM), torch",
            "estimator (CNN), torch",
        ):
            print(f"  per-step inference, {key:<24} {online[key] * 1e6:8.1f} us")
        for key in ("C3 loop", "C3 loop, estimator at every step too", "C3 loop, torch inference"):
            rtf, det_us, est_us, sim_s = online[key]
            target = "   (target >= 3 x)" if key != "C3 loop, torch inference" else ""
            print(
                f"  {key:<38} real-time factor {rtf:6.2f} x  (detector {det_us:.0f} us, estimator "
                f"{est_us:.0f} us per inference; {sim_s:.1f} s trial){target}"
            )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
