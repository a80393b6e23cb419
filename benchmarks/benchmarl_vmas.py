"""BenchMARL's MAPPO and IPPO on VMAS tasks, with BenchMARL's own shipped configs: the field's baselines.

Runs in BenchMARL's own environment (its pins differ from seqmarl's: it pulls torch 2.14 and
torchrl), through BenchMARL's Python API (``benchmarl.experiment.Experiment``), with the task's,
the algorithm's, the MLP's and the experiment's YAML defaults as BenchMARL ships them. Only what
makes the runs comparable with seqmarl's is set: the frame budget (one frame = one real env step
of one copy), the evaluation schedule and episode count, CPU devices, no rendering, the CSV logger
(no wandb) and the seed.

Evaluation is BenchMARL's: greedy (``evaluation_deterministic_actions``), episodes of the task's
``max_steps``, team return = the mean over agents of each agent's summed episode reward, as VMAS
reports a step's reward per agent (BenchMARL's ``eval/reward/episode_reward_mean``). seqmarl's side
of the comparison evaluates the same way (``team_reward="mean"``).

Every run writes ``<out>/<task>/<algorithm>/seed_<seed>.json``: the learning curve (frames, the
evaluation episodes' returns), wall and CPU seconds, the versions and the configs as run; finished
runs are skipped. A run that fails (MAPPO's policy diverged to NaN actions on simple_spread, which
VMAS refuses with an ``AssertionError``) is a result, not a crash of the benchmark: its JSON keeps
the evaluations made before, ``failure`` says what and at which frame, and its final return is
the last evaluation's (the best case for the failed run: a NaN policy cannot act).

Set-up (once; see benchmarks/README.md, "BenchMARL's MAPPO and IPPO on VMAS")::

    python3.11 -m venv /work/venv-bm
    /work/venv-bm/bin/pip install torch==2.13.0 && /work/venv-bm/bin/pip install benchmarl vmas

Run::

    OMP_NUM_THREADS=1 /work/venv-bm/bin/python benchmarks/benchmarl_vmas.py --tasks balance \\
        --algorithms mappo ippo --seeds 0 1 2 --frames 300000
"""

from __future__ import annotations

import os

os.environ.setdefault("OMP_NUM_THREADS", "1")

import argparse
import json
import resource
import tempfile
import time
from pathlib import Path
from typing import Any

ALGORITHMS = ("mappo", "ippo")
TASKS = ("balance", "navigation", "simple_spread", "sampling", "transport")
#: BenchMARL's on-policy iteration (``on_policy_collected_frames_per_batch`` in its experiment YAML)
FRAMES_PER_BATCH = 6000


def cpu_seconds() -> float:
    usage = resource.getrusage(resource.RUSAGE_SELF)
    return usage.ru_utime + usage.ru_stime


def logged_timers(folder: Path) -> dict[str, float]:
    """BenchMARL's ``timers/*`` scalars of a run (torchrl's CSV logger: ``scalars/timers_<key>.csv`` of
    ``step,value`` rows), each summed over the iterations; ``total_time`` is cumulative: its last value."""
    timers: dict[str, float] = {}
    for path in folder.rglob("timers_*.csv"):
        values = [float(line.split(",")[-1]) for line in path.read_text().splitlines() if line.strip()]
        name = path.stem.removeprefix("timers_")
        timers[name] = values[-1] if name == "total_time" else sum(values)
    return timers


def run_one(algorithm: str, task_name: str, seed: int, frames: int, eval_interval: int, eval_episodes: int) -> dict:
    """One BenchMARL experiment with its shipped defaults and the comparison's budget and evaluation."""
    import benchmarl
    import torch
    import vmas
    from benchmarl.algorithms import IppoConfig, MappoConfig
    from benchmarl.environments import VmasTask
    from benchmarl.experiment import Experiment, ExperimentConfig
    from benchmarl.models.mlp import MlpConfig

    torch.set_num_threads(1)
    algorithm_config = {"mappo": MappoConfig, "ippo": IppoConfig}[algorithm].get_from_yaml()
    task = getattr(VmasTask, task_name.upper()).get_from_yaml()
    config = ExperimentConfig.get_from_yaml()
    config.max_n_frames = frames
    config.evaluation_interval = eval_interval
    config.evaluation_episodes = eval_episodes
    config.evaluation_deterministic_actions = True
    config.sampling_device = config.train_device = config.buffer_device = "cpu"
    config.render = False
    config.loggers = ["csv"]
    config.create_json = True
    config.checkpoint_at_end = False
    config.checkpoint_interval = 0
    with tempfile.TemporaryDirectory() as folder:
        config.save_folder = folder
        experiment = Experiment(
            task=task,
            algorithm_config=algorithm_config,
            model_config=MlpConfig.get_from_yaml(),
            critic_model_config=MlpConfig.get_from_yaml(),
            seed=seed,
            config=config,
        )
        wall, cpu = time.perf_counter(), cpu_seconds()
        failure: dict[str, Any] | None = None
        try:
            experiment.run()
        except Exception as err:  # a diverged run is recorded, whatever BenchMARL raised
            failure = {"error": f"{type(err).__name__}: {err}".strip(), "frames_done": int(experiment.total_frames)}
        wall, cpu = time.perf_counter() - wall, cpu_seconds() - cpu
        (json_file,) = Path(folder).rglob("*.json")  # written at every evaluation: there after a failure too
        data = json.loads(json_file.read_text())
        timers = logged_timers(Path(folder))
    (run_data,) = (seeds for tasks in data.values() for algos in tasks.values() for seeds in algos.values())
    steps = sorted(
        (v for k, v in run_data[f"seed_{seed}"].items() if k.startswith("step_")), key=lambda v: v["step_count"]
    )
    if not steps:  # failed before its first evaluation: nothing to score
        raise RuntimeError(f"{algorithm} on {task_name} seed {seed} failed before any evaluation: {failure}")
    return {
        "algorithm": algorithm,
        "task": f"vmas/{task_name}",
        "seed": seed,
        "frames": frames,
        "curve": {
            "frames": [int(s["step_count"]) for s in steps],
            "returns": [[float(r) for r in s["return"]] for s in steps],
        },
        "final_return_mean": sum(steps[-1]["return"]) / len(steps[-1]["return"]),
        "failure": failure,
        "wall_s": wall,
        "cpu_s": cpu,
        # BenchMARL's own wall-clock timers (seconds, summed over iterations): collection + training is
        # the training wall time without evaluation
        "timers_s": timers,
        "versions": {"benchmarl": benchmarl.__version__, "vmas": vmas.__version__, "torch": torch.__version__},
        "configs": {
            "task": dict(task.config),
            "algorithm": {k: v for k, v in vars(algorithm_config).items() if not k.startswith("_")},
            "experiment": {k: v for k, v in vars(config).items() if k != "save_folder"},
        },
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--algorithms", nargs="+", default=list(ALGORITHMS), choices=ALGORITHMS)
    parser.add_argument("--tasks", nargs="+", default=["balance"], choices=TASKS)
    parser.add_argument("--seeds", nargs="+", type=int, default=[0, 1, 2])
    parser.add_argument("--frames", type=int, default=300_000, help="real env steps of one copy (BenchMARL frames)")
    parser.add_argument("--eval-interval", type=int, default=30_000, help=f"a multiple of {FRAMES_PER_BATCH}")
    parser.add_argument("--eval-episodes", type=int, default=10)
    parser.add_argument("--out", type=Path, default=Path(__file__).parent / "results" / "benchmarl")
    args = parser.parse_args()
    if args.eval_interval % FRAMES_PER_BATCH or args.frames % args.eval_interval:
        parser.error(f"--eval-interval must be a multiple of {FRAMES_PER_BATCH} and divide --frames")
    # seeds outermost: a budget cut short still leaves every task at the seeds done
    for seed in args.seeds:
        for task in args.tasks:
            for algorithm in args.algorithms:
                path = args.out / task / algorithm / f"seed_{seed}.json"
                if path.is_file():
                    continue
                result: dict[str, Any] = run_one(
                    algorithm, task, seed, args.frames, args.eval_interval, args.eval_episodes
                )
                path.parent.mkdir(parents=True, exist_ok=True)
                path.write_text(json.dumps(result, indent=1, default=str))
                failed = result["failure"]
                print(
                    f"{task:14s} {algorithm:6s} seed {seed}: return {result['final_return_mean']:.3f}, "
                    f"{result['wall_s']:.0f} s wall, {result['cpu_s']:.0f} s CPU"
                    + (f"; FAILED at frame {failed['frames_done']:,}: {failed['error']}" if failed else "")
                )


if __name__ == "__main__":
    main()
