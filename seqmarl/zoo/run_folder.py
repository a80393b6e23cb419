"""The run folder of one experiment, rl-zoo style.

Run folders are ``<log_folder>/<algo>/<env>_<N>/`` and hold:

===================== ==================================================================
``<env>.zip``         the final model with its options (:meth:`JointPolicy.save`: an SB3 zip
                      that ``JointPolicy.load`` restores with its acting order and encoding)
``best_model.zip``    the same, at the model's best evaluation (with ``--eval-freq`` > 0)
``evaluations.npz``   ``timesteps``, ``real_steps``, ``results``, ``ep_lengths`` (and
                      ``matrix_scores`` for matrix games), like SB3's ``EvalCallback``
``config.yml``        the merged YAML entry the run used (``env_kwargs`` included)
``args.yml``          the command's arguments; ``command.txt`` the command line
``events.out.*``      tensorboard events (and ``progress.csv``)
``rl_model_*.zip``    checkpoints (with ``--save-freq``)
``summary.json``      team return in the original env, steps, wall time
===================== ==================================================================
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import yaml

from seqmarl.files import atomic_path
from seqmarl.zoo.errors import UsageError


def write_text(path: Path, text: str) -> None:
    """Write a text file of a run folder atomically (never a partial file)."""
    with atomic_path(path) as tmp:
        tmp.write_text(text)


def safe_env_name(env_id: str) -> str:
    """The env id as a folder name: ``mpe2/simple_spread_v3`` → ``mpe2-simple_spread_v3``."""
    return env_id.replace("/", "-").replace(":", "-")


@dataclass
class RunFolder:
    """The files of one run under ``<log_folder>/<algo>/<env>_<N>/`` (see the module docstring).

    :param path: the run folder.
    :param env_id: the env id (the folder name is :func:`safe_env_name` of it).
    """

    path: Path
    env_id: str

    @classmethod
    def create(cls, log_folder: str | Path, algo: str, env_id: str) -> RunFolder:
        """A new numbered run folder (one more than the highest existing for this algo and env)."""
        root = Path(log_folder) / algo
        numbers = _run_numbers(root, env_id)
        path = root / f"{safe_env_name(env_id)}_{max(numbers, default=0) + 1}"
        path.mkdir(parents=True, exist_ok=False)
        return cls(path, env_id)

    @classmethod
    def find(cls, log_folder: str | Path, algo: str, env_id: str, exp_id: int = 0) -> RunFolder:
        """An existing run: number ``exp_id``, or the latest with ``exp_id=0`` (as rl-zoo's ``--exp-id``).

        :raises UsageError: when there is no such run.
        """
        root = Path(log_folder) / algo
        numbers = _run_numbers(root, env_id)
        if not numbers:
            raise UsageError(
                f"No runs of {algo} on {env_id!r} under {root}: train one first "
                f"(seqmarl train --algo {algo} --env {env_id} -f {log_folder}) or pass the right -f/--algo."
            )
        number = max(numbers) if exp_id == 0 else exp_id
        if number not in numbers:
            raise UsageError(f"No run {number} of {algo} on {env_id!r} under {root}; existing: {sorted(numbers)}.")
        return cls(root / f"{safe_env_name(env_id)}_{number}", env_id)

    @property
    def model_path(self) -> Path:
        return self.path / f"{safe_env_name(self.env_id)}.zip"

    @property
    def best_model_path(self) -> Path:
        return self.path / "best_model.zip"

    def checkpoint_path(self, timesteps: int) -> Path:
        """The checkpoint saved at ``timesteps`` (``--save-freq``; SB3's ``CheckpointCallback`` names)."""
        return self.path / f"rl_model_{timesteps}_steps.zip"

    def checkpoints(self) -> list[int]:
        """The timesteps of the run's checkpoints, in order."""
        found = []
        for path in self.path.glob("rl_model_*_steps.zip"):
            middle = path.name[len("rl_model_") : -len("_steps.zip")]
            if middle.isdigit():
                found.append(int(middle))
        return sorted(found)

    def alternatives(self, unusable: Path) -> str:
        """What else of this run can be loaded, for a message about ``unusable``."""
        options = []
        if unusable != self.model_path and self.model_path.is_file():
            options.append("the final model (no --load-best/--load-checkpoint)")
        if unusable != self.best_model_path and self.best_model_path.is_file():
            options.append("--load-best")
        options += [f"--load-checkpoint {n}" for n in self.checkpoints() if self.checkpoint_path(n) != unusable]
        if not options:
            return "this run has no other saved model; train it again (seqmarl train)."
        return "use " + " or ".join(options) + "."

    def read_config(self) -> dict[str, Any]:
        """The run's ``config.yml`` (the merged YAML entry, ``env_kwargs`` included)."""
        return yaml.safe_load((self.path / "config.yml").read_text()) or {}


def _run_numbers(root: Path, env_id: str) -> list[int]:
    prefix = safe_env_name(env_id) + "_"
    numbers = []
    for path in root.glob(f"{prefix}*"):
        suffix = path.name[len(prefix) :]
        if path.is_dir() and suffix.isdigit():
            numbers.append(int(suffix))
    return numbers
