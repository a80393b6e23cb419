"""``distill``: behaviour cloning (and DAgger) from the sequential joint policy (Appendix B.2.3).

Minimizing ``KL(pi_joint || prod_i pi_i)`` is, up to the joint policy's entropy, the sum of the
agents' cross-entropies on actions sampled from ``pi_joint``: independent behaviour cloning.
"""

from __future__ import annotations

import copy
import math
import time
from collections.abc import Callable, Mapping, Sequence
from typing import Any, Literal

import numpy as np
import torch as th
from stable_baselines3.common.base_class import BaseAlgorithm
from torch.nn import functional as F

from seqmarl.distill.collect import Collector, Dataset
from seqmarl.distill.policy import BoxLoss, DecentralizedPolicy
from seqmarl.joint import JointPolicy, check_env_matches
from seqmarl.sequential.env import SequentialEnv
from seqmarl.sequential.options import SequentialOptions
from seqmarl.sequential.parallel import as_parallel_env

Rollout = Literal["greedy", "stochastic"]
Labels = Literal["greedy", "sampled"]
_BOX_TOLERANCE = 0.1  # agreement threshold in the [-1, 1]-normalized action space


def _progress(total: int, desc: str, enabled: bool) -> Any:
    from tqdm.auto import tqdm

    return tqdm(total=total, desc=desc, disable=not enabled, leave=False, dynamic_ncols=True)


class EpisodeSplit:
    """Splits datasets by episode, so that validation measures generalization to unseen episodes.

    An episode keeps its side across calls: one that continues from one collection (a DAgger
    round) into the next is never part training, part validation.

    :param valid_fraction: share of each call's new episodes held out.
    :param rng: draws which new episodes are held out.
    """

    def __init__(self, valid_fraction: float, rng: np.random.Generator) -> None:
        self.valid_fraction, self.rng = valid_fraction, rng
        self._valid: dict[int, bool] = {}

    def __call__(self, data: Dataset) -> tuple[Dataset, Dataset]:
        episodes = np.unique(data.episode)
        new = np.array([e for e in episodes.tolist() if e not in self._valid], dtype=np.int64)
        fraction = self.valid_fraction
        n_valid = math.ceil(fraction * len(new)) if fraction > 0 and len(episodes) > 1 else 0
        held_out = set(self.rng.permutation(new)[:n_valid].tolist())
        self._valid.update({e: e in held_out for e in new.tolist()})
        valid_episodes = [e for e in episodes.tolist() if self._valid[e]]
        in_valid = np.isin(data.episode, valid_episodes)

        def subset(rows: np.ndarray) -> Dataset:
            return Dataset(**{name: getattr(data, name)[rows] for name in Dataset.__dataclass_fields__})

        return subset(~in_valid), subset(in_valid)


class _Trainer:
    """Fits a :class:`DecentralizedPolicy` to datasets; keeps the best weights by validation loss."""

    def __init__(self, policy: DecentralizedPolicy, learning_rate: float, batch_size: int, seed: int | None) -> None:
        self.policy = policy
        self.network = policy.network
        try:  # one fused kernel per step instead of a loop over the parameters, where torch has it
            self.optimizer = th.optim.Adam(self.network.parameters(), lr=learning_rate, fused=True)
        except (RuntimeError, TypeError):
            self.optimizer = th.optim.Adam(self.network.parameters(), lr=learning_rate)
        self.batch_size = batch_size
        self.generator = th.Generator().manual_seed(0 if seed is None else seed)

    def tensors(self, data: Dataset) -> dict[str, th.Tensor]:
        device = self.policy.device
        target_dtype = th.long if self.policy.discrete else th.float32
        return {
            "own": th.as_tensor(data.own, dtype=th.float32, device=device),
            "agent": th.as_tensor(data.agent, dtype=th.long, device=device),
            "target": th.as_tensor(data.target, dtype=target_dtype, device=device),
            "mask": th.as_tensor(data.mask, dtype=th.bool, device=device),
        }

    def losses(self, batch: dict[str, th.Tensor]) -> th.Tensor:
        """Per-decision loss: cross-entropy (Discrete) or Gaussian NLL / squared error (Box)."""
        out = self.network(batch["own"], batch["agent"])
        target, mask = batch["target"], batch["mask"]
        if self.policy.discrete:
            logits = out.masked_fill(~mask, float("-inf"))
            offsets = self.policy.encoder.component_offsets
            return sum(  # type: ignore[return-value]
                F.cross_entropy(logits[:, offsets[c] : offsets[c + 1]], target[:, c], reduction="none")
                for c in range(len(offsets) - 1)
            )
        weight = mask.to(out.dtype)
        if self.policy.box_loss == "mse":
            return (((out - target) ** 2) * weight).sum(-1)
        log_std = self.network.log_std[batch["agent"]]
        nll = 0.5 * ((target - out) / log_std.exp()) ** 2 + log_std + 0.5 * math.log(2 * math.pi)
        return (nll * weight).sum(-1)

    def evaluate(self, data: Dataset) -> tuple[float, float, float]:
        """``(mean loss, agreement, joint agreement)`` on ``data``."""
        if len(data) == 0:
            return float("nan"), float("nan"), float("nan")
        batch = self.tensors(data)
        with th.no_grad():
            loss = float(self.losses(batch).mean())
            out = self.network(batch["own"], batch["agent"])
        choices = self.policy.common_actions(out, data.mask, data.agent, deterministic=True)
        if self.policy.discrete:
            agree = np.all(choices == data.target, axis=-1)
        else:
            error = np.where(data.mask, np.abs(choices - data.target), 0.0)
            agree = np.max(error, axis=-1, initial=0.0) < _BOX_TOLERANCE
        _, step_index = np.unique(data.step, return_inverse=True)
        disagreements = np.bincount(step_index, weights=~agree)
        return loss, float(agree.mean()), float(np.mean(disagreements == 0))

    def fit(
        self,
        train: Dataset,
        valid: Dataset,
        epochs: int,
        patience: int,
        phase: str,
        curve: list[dict[str, Any]],
        progress_bar: bool,
    ) -> None:
        batch_all = self.tensors(train)
        n = len(train)
        best_loss, best_state, stale = float("inf"), copy.deepcopy(self.network.state_dict()), 0
        bar = _progress(epochs, f"distill ({phase})", progress_bar)
        for epoch in range(1, epochs + 1):
            self.network.train()
            order = th.randperm(n, generator=self.generator)
            total = 0.0
            for start in range(0, n, self.batch_size):
                rows = order[start : start + self.batch_size].to(self.policy.device)
                loss = self.losses({k: v[rows] for k, v in batch_all.items()}).mean()
                self.optimizer.zero_grad()
                loss.backward()
                self.optimizer.step()
                total += float(loss.detach()) * len(rows)
            self.network.eval()
            valid_loss, agreement, joint_agreement = self.evaluate(valid) if len(valid) else self.evaluate(train)
            curve.append(
                {
                    "phase": phase,
                    "epoch": epoch,
                    "train_loss": total / max(n, 1),
                    "valid_loss": valid_loss,
                    "valid_agreement": agreement,
                    "valid_joint_agreement": joint_agreement,
                }
            )
            bar.update(1)
            bar.set_postfix(train=f"{total / max(n, 1):.4f}", valid=f"{valid_loss:.4f}", agree=f"{agreement:.3f}")
            if not math.isfinite(best_loss) or valid_loss < best_loss - 1e-6 * max(1.0, abs(best_loss)):
                best_loss, best_state, stale = valid_loss, copy.deepcopy(self.network.state_dict()), 0
            else:
                stale += 1
                if stale >= patience:
                    break
        bar.close()
        self.network.load_state_dict(best_state)


def _environments(
    model: BaseAlgorithm | JointPolicy,
    env_fn: Callable[[], Any],
    n_envs: int,
    options: SequentialOptions | Mapping[str, Any] | None,
) -> tuple[JointPolicy, list[Any]]:
    if not callable(env_fn):
        raise TypeError(
            f"env_fn must be a factory that builds a new PettingZoo env, got {type(env_fn).__name__}: "
            "pass e.g. `lambda: simple_spread_v3.parallel_env()`."
        )
    built = [env_fn() for _ in range(n_envs)]
    if len({id(env) for env in built}) < n_envs:
        raise ValueError("env_fn returned the same env instance twice; it must build a new env on every call.")
    first = built[0]
    # JointPolicy checks that the model was trained on this env's SequentialEnv (same spaces).
    if isinstance(model, JointPolicy):
        if options is not None:
            raise ValueError("A JointPolicy knows its options: do not pass them to distill as well.")
        check_env_matches(first, model.encoder, model.options)
        joint = model
    else:
        joint = JointPolicy(model, first, options)
    envs = [env.parallel_env if isinstance(env, SequentialEnv) else as_parallel_env(env) for env in built]
    for env in envs[1:]:
        if tuple(env.possible_agents) != tuple(envs[0].possible_agents):
            raise ValueError("env_fn built envs with different agents; every copy must be the same env.")
    return joint, envs


def distill(
    model: BaseAlgorithm | JointPolicy,
    env_fn: Callable[[], Any],
    n_samples: int = 20_000,
    rollout: Rollout = "greedy",
    labels: Labels | None = None,
    shared: bool = True,
    net_arch: Sequence[int] = (64, 64),
    box_loss: BoxLoss = "gaussian",
    n_envs: int = 64,
    epochs: int = 100,
    batch_size: int = 256,
    learning_rate: float = 1e-3,
    valid_fraction: float = 0.1,
    patience: int = 5,
    dagger_iterations: int = 0,
    dagger_samples: int | None = None,
    dagger_epochs: int | None = None,
    seed: int | None = 0,
    progress_bar: bool = True,
    device: str = "cpu",
    options: SequentialOptions | Mapping[str, Any] | None = None,
) -> DecentralizedPolicy:
    """Distill a sequentially trained model into decentralized per-agent policies.

    Plays the sequential joint policy in the original PettingZoo env, records each agent's own
    observation and chosen action, and fits each agent's policy by cross-entropy (Discrete,
    MultiDiscrete) or Gaussian log-likelihood / squared error (Box).

    .. code-block:: python

        policy = seqmarl.distill(model, lambda: simple_spread_v3.parallel_env(), n_samples=50_000)
        print(policy.info.agreement)                  # action agreement on held-out episodes
        policy.evaluate(simple_spread_v3.parallel_env(), n_eval_episodes=100)

    :param model: an SB3 / sb3-contrib model trained on a :class:`~seqmarl.SequentialEnv`, or its
        :class:`~seqmarl.JointPolicy` (e.g. ``JointPolicy.load(path)``, which knows its options).
    :param env_fn: factory of the PettingZoo env (or of the ``SequentialEnv`` the model was trained on).
    :param n_samples: agent decisions to record for behaviour cloning.
    :param rollout: the sequential policy moves the env with its ``"greedy"`` or ``"stochastic"`` actions.
    :param labels: targets: the joint policy's ``"greedy"`` action (each agent gets a deterministic
        target, conditioned on the previous agents' greedy actions) or its ``"sampled"`` one (the
        paper's KL objective). Default: ``"greedy"`` for greedy rollouts, ``"sampled"`` otherwise.
    :param shared: one network for all agents with the agent id (default), or one per agent.
    :param net_arch: hidden layer sizes.
    :param box_loss: ``"gaussian"`` or ``"mse"`` for Box actions.
    :param n_envs: env copies played in lockstep (the model is queried in batches).
    :param epochs: maximum training epochs per phase.
    :param batch_size: minibatch size.
    :param learning_rate: Adam learning rate.
    :param valid_fraction: share of episodes held out for validation and early stopping.
    :param patience: epochs without validation improvement before stopping (best weights kept).
    :param dagger_iterations: DAgger rounds: the decentralized policy moves the env, the
        sequential policy relabels the visited states, the policy is retrained on all data.
    :param dagger_samples: decisions per DAgger round (default ``n_samples // 2``).
    :param dagger_epochs: maximum training epochs per DAgger round (default ``epochs``); each
        round continues from the previous round's best weights.
    :param seed: seeds episodes, network initialization, sampling and the split.
    :param progress_bar: show tqdm progress bars.
    :param device: torch device of the decentralized networks.
    :param options: the :class:`~seqmarl.SequentialOptions` the model was trained with, when
        ``env_fn`` builds a PettingZoo env and ``model`` is not a ``JointPolicy``.
    :return: the :class:`DecentralizedPolicy`; ``policy.info`` holds the training curve,
        action agreement and timings.
    """
    if rollout not in ("greedy", "stochastic"):
        raise ValueError(f"rollout must be 'greedy' or 'stochastic', not {rollout!r}.")
    labels = labels if labels is not None else ("greedy" if rollout == "greedy" else "sampled")
    if labels not in ("greedy", "sampled"):
        raise ValueError(f"labels must be 'greedy' or 'sampled', not {labels!r}.")
    dagger_epochs = epochs if dagger_epochs is None else dagger_epochs
    for name, value in (
        ("n_samples", n_samples),
        ("n_envs", n_envs),
        ("epochs", epochs),
        ("dagger_epochs", dagger_epochs),
        ("batch_size", batch_size),
    ):
        if int(value) != value or value < 1:
            raise ValueError(f"{name} must be a positive integer, got {value}.")
    if not 0.0 <= valid_fraction < 1.0:
        raise ValueError(f"valid_fraction must be in [0, 1), got {valid_fraction}.")
    if dagger_iterations < 0:
        raise ValueError(f"dagger_iterations must be >= 0, got {dagger_iterations}.")
    wall, cpu = time.perf_counter(), time.process_time()
    if seed is not None:
        th.manual_seed(seed)
    joint, envs = _environments(model, env_fn, n_envs, options)
    first = envs[0]
    agents = joint.possible_agents
    policy = DecentralizedPolicy(
        agents,
        {a: first.observation_space(a) for a in agents},
        {a: first.action_space(a) for a in agents},
        shared=shared,
        net_arch=net_arch,
        box_loss=box_loss,
        options=joint.options,
        device=device,
    )
    rng = np.random.default_rng(seed)
    collector = Collector(joint, envs, seed=None if seed is None else seed + 1)
    label_greedy = labels == "greedy"
    behaviour: bool | None = None if (rollout == "greedy") == label_greedy else rollout == "greedy"
    info = policy.info

    started = time.perf_counter()
    with _progress(n_samples, "rollouts", progress_bar) as bar:
        data = collector.collect(n_samples, label_greedy, behaviour, progress=bar)
    info.collect_s += time.perf_counter() - started
    split = EpisodeSplit(valid_fraction, rng)
    train, valid = split(data)
    std = train.own.std(axis=0)
    policy.network.obs_mean.copy_(th.as_tensor(train.own.mean(axis=0)))
    policy.network.obs_std.copy_(th.as_tensor(np.where(std > 1e-6, std, 1.0)))

    trainer = _Trainer(policy, learning_rate, batch_size, seed)
    started = time.perf_counter()
    trainer.fit(train, valid, epochs, patience, "bc", info.curve, progress_bar)
    info.train_s += time.perf_counter() - started

    per_round = dagger_samples if dagger_samples is not None else max(1, n_samples // 2)
    for iteration in range(1, dagger_iterations + 1):
        started = time.perf_counter()
        with _progress(per_round, f"DAgger {iteration} rollouts", progress_bar) as bar:
            new = collector.collect(per_round, label_greedy, policy, progress=bar)
        info.collect_s += time.perf_counter() - started
        new_train, new_valid = split(new)
        # one collector numbers steps and episodes across its calls: the ids are unique already
        train = Dataset.concatenate([train, new_train], renumber=False)
        valid = Dataset.concatenate([valid, new_valid], renumber=False)
        started = time.perf_counter()
        trainer.fit(train, valid, dagger_epochs, patience, f"dagger-{iteration}", info.curve, progress_bar)
        info.train_s += time.perf_counter() - started

    _, info.agreement, info.joint_agreement = trainer.evaluate(valid if len(valid) else train)
    info.n_train, info.n_valid = len(train), len(valid)
    info.n_samples = info.n_train + info.n_valid
    info.wall_s = time.perf_counter() - wall
    info.cpu_s = time.process_time() - cpu
    return policy
