"""T-PPO on the tasks MARL papers report, against the SB3 user's shared-policy PPO, at equal real steps.

For each task and seed, every method trains for the same number of **real** env steps (one step
of the PettingZoo env = one transition of every agent) and is evaluated in the raw env on the
same evaluation episodes (episode ``i`` reset with ``10_000 + i``), greedily and with sampled
actions (torch seeded): the table reports the task's ``Task.eval_policy`` (greedy, except LBF and
RWARE, where EPyMARL's actor-critic results sample at test time and where greedy policies of
these budgets score at or below random), with the other mode shown beside it:

``tppo``            T-PPO as shipped: as ``seqmarl train --algo ppo`` builds it (the task's zoo entry), no
                    extractor; labelled with what its entry adds to the paper's T-PPO (e.g.
                    "T-PPO + individual credit, no agent id, random order")
``tppo-paper``      the paper's T-PPO (Algorithm 1 with SB3's PPO, team credit, the agent id, a fixed
                    order, SB3's rollout buffer) with the entry's PPO settings: trained only where the
                    entry adds something, else the same runs as ``tppo``
``tppo-attention``  the same with :class:`~seqmarl.AgentAttentionExtractor`
``tdqn``            T-DQN (``--algo dqn``), where actions are Discrete
``shared``          shared-policy PPO on SuperSuit (``benchmarks/shared_policy.py``): the same PPO
                    settings and network (the entry's, without an extractor), ``n_steps / n_agents``
                    per agent slot (so each update sees the same samples and real steps as T-PPO's),
                    and the discount and GAE lambda per real step that T-PPO's per-sub-step values make
``shared-team``     the same, every agent trained on the team reward (EPyMARL's common reward)
                    instead of its own: where agents' rewards differ (LBF, RWARE, MPE's local
                    terms) it tells the credit signal apart from the transformation
``shared-id``       the same as ``shared`` with the agent's one-hot id appended (SuperSuit's
                    ``agent_indicator``), as T-PPO's observation has it unless ``agent_id=False``
``shared-bootstrap`` the same as ``shared`` with time limits told to SB3 (``TimeLimit.truncated``):
                    SuperSuit's route ends the value at a time limit, seqmarl's envs bootstrap it
``tppo-terminal``   T-PPO with time limits as terminal states (SB3 told no done is a truncation), as
                    SuperSuit's route treats them: the converse of ``shared-bootstrap``
``tppo-team``       T-PPO with the team credit, where the zoo entry trains with individual credit
                    (:mod:`seqmarl.algos.individual_credit`, ``credit="team"``: plain PPO)
``noshare``         T-PPO with ``share_actions=False`` (the agents do not see the previous actions)
``distilled``       the zoo-entry T-PPO distilled into decentralized per-agent policies

MaskablePPO (``ppo_mask``) replaces PPO on tasks with action masks (SMAX), for T-PPO and the shared
route alike. Team return follows the family's papers (``Task.team_reward``): the mean over agents
where all agents get the same reward (MPE, VMAS, MaMuJoCo, SMAX), the sum where rewards are
individual (LBF: normalised, 1 = all food collected; RWARE: deliveries); SMAX also reports the
win rate.

Every run writes ``<log-folder>/<task>/<method>/<task>_<seed>/`` (``evaluations.npz`` as
``seqmarl train`` writes it, for ``seqmarl plot``, and ``result.json``); finished runs are skipped,
so the suite can be split over processes (``--tasks``, ``--methods``) and resumed. ``--report``
only gathers the runs: table, JSON, one learning-curve figure per task.

    OMP_NUM_THREADS=1 python benchmarks/suite.py --tasks spread lbf-2p --seeds 0 1 2
    OMP_NUM_THREADS=1 python benchmarks/suite.py --report --out benchmarks/results/suite.json

SMAX needs JaxMARL's own environment (gymnasium < 1.4, see README): run ``--tasks smax-3m smax-2s3z``
there with ``XLA_FLAGS="--xla_cpu_multi_thread_eigen=false intra_op_parallelism_threads=1"``.
"""

from __future__ import annotations

import os

os.environ.setdefault("OMP_NUM_THREADS", "1")

import argparse
import json
import platform
import sys
import time
import warnings
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from tempfile import TemporaryDirectory
from typing import Any, cast

import numpy as np
import torch as th
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.vec_env import VecEnvWrapper, VecMonitor

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from shared_policy import homogenize, shared_policy_act, shared_policy_vec_env, team_reward_env
from suite_stats import VERDICT_RULE, aggregate, normalised, plot_aggregate, probability_of_improvement, seed_estimates

from seqmarl import AgentAttentionExtractor, distill, evaluate_decentralized, evaluate_joint
from seqmarl.envs.families import NATIVE_BATCHES, make_family_batch
from seqmarl.evaluation import WinRate, play_episodes
from seqmarl.joint import JointPolicy
from seqmarl.sequential.options import SequentialOptions
from seqmarl.zoo.callbacks import EVALUATIONS_FILE
from seqmarl.zoo.experiment import build_model, build_vec_env, make_env, resolve_config
from seqmarl.zoo.hyperparams import load_entry_or_default

#: the label of a run that recorded none (it predates labels): it names no configuration
UNLABELLED = "label not recorded: runs of an earlier report"
#: ``--conf``: the zoo YAML (a folder of ``<algo>.yml`` or one file, as ``seqmarl train -conf``);
#: ``None`` is seqmarl's ``zoo_configs``
CONFIG: Path | None = None
METHODS = ("tppo", "tppo-paper", "tppo-attention", "tdqn", "shared", "shared-team", "shared-id", "shared-bootstrap",
           "tppo-terminal", "tppo-team", "noshare", "distilled")  # fmt: skip
EVAL_SEED = 10_000
#: the evaluation with sampled actions: its ``Task.eval_policy`` name and its result.json field
STOCHASTIC = "stochastic"


@dataclass(frozen=True)
class Task:
    """One benchmark task.

    :param env_id: the seqmarl family id (``seqmarl.envs.make``).
    :param real_steps: training budget in real env steps (every method).
    :param team_reward: how the papers of the family add the agents' rewards (``"mean"``/``"sum"``).
    :param shared_wrappers: SuperSuit wrappers the shared policy needs (``shared_policy.homogenize``).
    :param eval_episodes: final evaluation episodes; ``curve_points`` evaluations of
        ``curve_episodes`` episodes make the learning curve.
    :param env_kwargs: arguments of the env (on top of its zoo entry's).
    :param masked: the task has action masks: MaskablePPO for T-PPO and the shared route.
    :param eval_policy: the evaluation the table reports, ``"greedy"`` or ``"stochastic"`` (sampled
        actions); both are measured.
    """

    env_id: str
    real_steps: int
    team_reward: str
    shared_wrappers: tuple[str, ...] = ()
    eval_episodes: int = 20
    curve_points: int = 10
    curve_episodes: int = 5
    env_kwargs: dict[str, Any] = field(default_factory=dict)
    masked: bool = False
    discrete: bool = True
    note: str = ""
    eval_policy: str = "greedy"

    def __post_init__(self) -> None:
        if self.eval_policy not in ("greedy", STOCHASTIC):
            raise ValueError(f"eval_policy must be 'greedy' or {STOCHASTIC!r}, not {self.eval_policy!r}.")

    @property
    def algo(self) -> str:
        return "ppo_mask" if self.masked else "ppo"


TASKS: dict[str, Task] = {
    # 50 final episodes where the distillation gap is a few % of a small span (20 gave +-4 % of SE)
    "spread": Task("mpe2/simple_spread_v3", 100_000, "mean", env_kwargs={"N": 3}, eval_episodes=50),
    "speaker-listener": Task("mpe2/simple_speaker_listener_v4", 100_000, "mean",
                             ("pad_observations", "pad_action_space", "agent_indicator"),
                             note="roles differ: padded spaces + agent id for the shared policy"),
    # EPyMARL's actor-critic methods sample their actions at test time (its `soft_policies` selector);
    # greedy PPO policies at these budgets score at or below random on LBF
    "lbf-2p": Task("lbf/Foraging-8x8-2p-3f-v3", 150_000, "sum", eval_episodes=50, eval_policy="stochastic"),
    "lbf-3p": Task("lbf/Foraging-8x8-3p-3f-v3", 150_000, "sum", eval_episodes=50, eval_policy="stochastic"),
    "rware": Task("rware/rware-tiny-2ag-v2", 150_000, "sum", eval_episodes=5, curve_points=5, curve_episodes=2,
                  eval_policy="stochastic"),
    "vmas-balance": Task("vmas/balance", 50_000, "mean", discrete=False, eval_episodes=10, curve_points=5,
                         curve_episodes=3),
    "smax-3m": Task("smax/3m", 100_000, "mean", ("black_death",), masked=True,
                    note="dead units keep a zero slot (black_death) for SuperSuit"),
    "smax-2s3z": Task("smax/2s3z", 100_000, "mean", ("black_death",), masked=True,
                      note="dead units keep a zero slot (black_death) for SuperSuit"),
    "mamujoco-halfcheetah": Task("mamujoco/HalfCheetah-6x1", 100_000, "mean",
                                 ("pad_observations", "agent_indicator"), discrete=False, eval_episodes=10,
                                 curve_points=5, curve_episodes=2,
                                 note="observations of different sizes: padded + agent id for the shared policy"),
}  # fmt: skip


class Run:
    """One (task, method, seed): its folder, its learning curve and its result."""

    def __init__(self, root: Path, task_name: str, method: str, seed: int) -> None:
        self.task_name, self.task, self.method, self.seed = task_name, TASKS[task_name], method, seed
        self.path = root / task_name / method / f"{task_name}_{seed}"
        self.timesteps: list[int] = []
        self.real_steps: list[int] = []
        self.results: list[list[float]] = []
        self.ep_lengths: list[list[int]] = []

    @property
    def done(self) -> bool:
        return (self.path / "result.json").is_file()

    def record(self, timesteps: int, real_steps: int, returns: list[float], lengths: list[int]) -> None:
        self.timesteps.append(int(timesteps))
        self.real_steps.append(int(real_steps))
        self.results.append([float(r) for r in returns])
        self.ep_lengths.append([int(n) for n in lengths])

    def save(self, result: dict[str, Any]) -> None:
        self.path.mkdir(parents=True, exist_ok=True)
        if self.timesteps:
            # one value per evaluation (the mean of its episodes): curve points and the final
            # evaluation play different numbers of episodes
            np.savez(self.path / EVALUATIONS_FILE, timesteps=np.array(self.timesteps),
                     real_steps=np.array(self.real_steps), results=np.array([np.mean(r) for r in self.results]),
                     ep_lengths=np.array([np.mean(n) for n in self.ep_lengths]))  # fmt: skip
        # seqmarl plot reads the env id from summary.json; result.json marks the run finished
        (self.path / "summary.json").write_text(json.dumps({"env": self.task_name, "algo": self.method}))
        (self.path / "result.json").write_text(json.dumps(result, indent=2))


#: ``evaluate(n_episodes, deterministic) -> (returns, lengths, win rate or None)``
Evaluator = Callable[[int, bool], tuple[list[float], list[int], float | None]]


def final_evaluations(evaluate: Evaluator, task: Task) -> tuple[dict[str, Any], list[float], list[int]]:
    """Greedy and sampled final evaluations: result fields, and the returns/lengths of the task's mode.

    The greedy one fills ``return_mean``/``returns``/``win_rate``, the sampled one ``stochastic``;
    torch is seeded before sampling so that a rerun plays the same actions.
    """
    fields: dict[str, Any] = {}
    of_mode: tuple[list[float], list[int]] = ([], [])
    for deterministic in (True, False):
        if not deterministic:
            th.manual_seed(EVAL_SEED)
        returns, lengths, win_rate = evaluate(task.eval_episodes, deterministic)
        values = {"return_mean": float(np.mean(returns)), "return_std": float(np.std(returns)), "returns": returns,
                  "win_rate": win_rate}  # fmt: skip
        if deterministic:
            fields.update(values)
        else:
            fields[STOCHASTIC] = values
        if deterministic == (task.eval_policy == "greedy"):
            of_mode = (returns, lengths)
    return fields, *of_mode


class CurveCallback(BaseCallback):
    """Evaluates every ``budget / points`` real steps and stops training at the real-step budget."""

    def __init__(self, run: Run, evaluate: Evaluator, real_steps_of: Callable[[BaseCallback], int]) -> None:
        super().__init__()
        self.run, self.evaluate, self.real_steps_of = run, evaluate, real_steps_of
        self.every = max(run.task.real_steps // run.task.curve_points, 1)
        self.next = 0
        self.eval_wall = self.eval_cpu = 0.0

    def _on_step(self) -> bool:
        real = self.real_steps_of(self)
        if real >= self.next:
            self.next = real + self.every
            start, cpu = time.perf_counter(), time.process_time()
            returns, lengths, _ = self.evaluate(self.run.task.curve_episodes, self.run.task.eval_policy == "greedy")
            self.eval_wall += time.perf_counter() - start
            self.eval_cpu += time.process_time() - cpu
            self.run.record(self.num_timesteps, real, returns, lengths)
        return real < self.run.task.real_steps


class TimeLimitAsTerminal(VecEnvWrapper):
    """Marks no done as a time limit, so that SB3 does not bootstrap there (SuperSuit's route does not either)."""

    def reset(self) -> Any:
        return self.venv.reset()

    def step_wait(self) -> Any:
        observations, rewards, dones, infos = self.venv.step_wait()
        for info in infos:
            info["TimeLimit.truncated"] = False
        return observations, rewards, dones, infos


EXTRACTOR_KEYS = ("features_extractor_class", "features_extractor_kwargs")


def entry_policy_kwargs(algo: str, env_id: str) -> dict[str, Any]:
    """The zoo entry's ``policy_kwargs`` (of ``default`` where the env has no entry), as written."""
    return dict(load_entry_or_default(algo, env_id, CONFIG)[1].get("policy_kwargs") or {})


def is_attention(policy_kwargs: dict[str, Any]) -> bool:
    return str(policy_kwargs.get("features_extractor_class", "")).endswith("AgentAttentionExtractor")


#: what a zoo entry may add to the paper's T-PPO: ``(entry key, test on its value, label)``
_DEVIATIONS: tuple[tuple[str, Callable[[Any], bool], str], ...] = (
    ("rollout_buffer_class", lambda v: str(v).endswith("IndividualCreditRolloutBuffer"), "individual credit"),
    ("rollout_buffer_class", lambda v: str(v).endswith("ExpectileRolloutBuffer"), "expectile critic"),
    ("agent_id", lambda v: v is False, "no agent id"),
    ("share_actions", lambda v: v is False, "no shared actions"),
    ("order", lambda v: v not in (None, "fixed"), "random order"),
    ("include_state", lambda v: v is True, "global state"),
)


def entry_deviations(task: Task) -> list[str]:
    """What the task's zoo entry adds to the paper's T-PPO (the extractor aside: ``tppo`` drops it)."""
    entry = load_entry_or_default(task.algo, task.env_id, CONFIG)[1]
    found = [label for key, test, label in _DEVIATIONS if key in entry and test(entry[key])]
    if entry.get("rollout_buffer_class") and not found:
        found.append(f"{str(entry['rollout_buffer_class']).rsplit('.', 1)[-1]}")
    return found


def method_label(method: str, task: Task) -> str:
    """The name of what ran, for every table cell and column: T-PPO is the paper's; additions are named."""
    if method == "tppo":
        added = entry_deviations(task)
        return "T-PPO" + (" + " + ", ".join(added) if added else "")
    return METHOD_NAMES[method]


METHOD_NAMES = {"tppo": "T-PPO", "tppo-paper": "T-PPO (paper)", "tppo-attention": "T-PPO + attention",
                "tdqn": "T-DQN", "shared": "shared PPO (SuperSuit)", "shared-team": "shared PPO, team reward",
                "shared-id": "shared PPO + agent id", "shared-bootstrap": "shared PPO, time limits bootstrapped",
                "tppo-terminal": "T-PPO, time limits terminal", "tppo-team": "T-PPO, team credit",
                "noshare": "T-PPO, no shared actions", "distilled": "distilled T-PPO"}  # fmt: skip


def seqmarl_algo(run: Run) -> tuple[str, dict[str, Any]]:
    """The algorithm and the ``-params`` overrides of a seqmarl method.

    ``tppo`` / ``noshare`` keep the entry's network (``net_arch``, ...) without its extractor;
    ``tppo-attention`` puts :class:`~seqmarl.AgentAttentionExtractor` on it (with the entry's
    extractor settings where the entry names that extractor).
    """
    algo = "dqn" if run.method == "tdqn" else run.task.algo
    overrides: dict[str, Any] = {}
    if run.method in ("tppo", "tppo-paper", "tppo-attention", "tppo-terminal", "tppo-team", "noshare"):
        written = entry_policy_kwargs(algo, run.task.env_id)
        network = {k: v for k, v in written.items() if k not in EXTRACTOR_KEYS}
        overrides["policy_kwargs"] = network  # MLP, whatever extractor the zoo entry names
        if run.method == "tppo-attention":
            extractor_kwargs = written.get("features_extractor_kwargs") if is_attention(written) else None
            overrides["policy_kwargs"] = {**network, "features_extractor_class": AgentAttentionExtractor,
                                          **({"features_extractor_kwargs": extractor_kwargs} if extractor_kwargs
                                             else {})}  # fmt: skip
            overrides["agent_id"] = True  # the extractor's queries are made from the acting agent's id
    if run.method == "noshare":
        overrides["share_actions"] = False
    if run.method == "tppo-paper":  # Algorithm 1 with SB3's PPO: what the entry adds, taken out
        overrides.update({"rollout_buffer_class": None, "rollout_buffer_kwargs": None, "agent_id": True,
                          "share_actions": True, "order": "fixed", "include_state": False})  # fmt: skip
    if run.method == "tppo-team":
        written = load_entry_or_default(algo, run.task.env_id, CONFIG)[1]
        if not str(written.get("rollout_buffer_class", "")).endswith("IndividualCreditRolloutBuffer"):
            raise ValueError(f"{run.task.env_id}: the zoo entry trains with the team credit already; tppo-team "
                             "is the same run as tppo.")  # fmt: skip
        overrides["rollout_buffer_kwargs"] = {**(written.get("rollout_buffer_kwargs") or {}), "credit": "team"}
    return algo, overrides


@dataclass
class Trainer:
    """A method's model and training env, how to evaluate it, and how to count its real steps."""

    model: Any
    vec_env: Any
    evaluate: Evaluator
    real_steps_of: Callable[[Any], int]
    n_agents: int
    callbacks: list[BaseCallback]
    info: dict[str, Any]
    save: Callable[[Path], None] | None = None


def build_seqmarl(run: Run, native_batch: bool = True) -> Trainer:
    """T-PPO / T-DQN as ``seqmarl train`` builds them (the zoo entry, with the method's overrides).

    :param native_batch: step the family's native batch where it has one (VMAS, JaxMARL), as
        ``seqmarl train`` does; ``False`` steps one env object per copy, as the shared route does.
    """
    algo, overrides = seqmarl_algo(run)
    config, env_kwargs = resolved(run)
    if config.options.team_reward != run.task.team_reward:
        raise ValueError(f"{run.task.env_id}: the zoo entry trains on the {config.options.team_reward!r} team "
                         f"reward; the suite reports the {run.task.team_reward!r}: make them agree.")  # fmt: skip

    def env_fn() -> Any:
        return make_env(run.task.env_id, env_kwargs, config.parallel_wrappers)

    native = None
    if native_batch and not config.parallel_wrappers and has_native_batch(run.task):

        def native(num_envs: int, batch_seed: int | None) -> Any:
            return make_family_batch(run.task.env_id, num_envs, batch_seed, **env_kwargs)

    vec_env = build_vec_env(env_fn, config, run.seed, native_batch=native)
    if run.method == "tppo-terminal":
        vec_env = TimeLimitAsTerminal(vec_env)
    model = build_model(config, vec_env, run.seed, "cpu", 0)
    eval_env = env_fn()

    def evaluate(n: int, deterministic: bool) -> tuple[list[float], list[int], float | None]:
        wins = WinRate()
        returns, lengths = cast(tuple[list[float], list[int]], evaluate_joint(
            JointPolicy(model, eval_env, config.options, seed=EVAL_SEED), eval_env, n_eval_episodes=n,
            deterministic=deterministic, seed=EVAL_SEED, return_episode_rewards=True,
            episode_end_callback=wins))  # fmt: skip
        return returns, lengths, wins.rate

    def save(path: Path) -> None:
        JointPolicy(model, eval_env, config.options).save(path)

    info = {"algo": algo, "overrides": {k: str(v) for k, v in overrides.items()}, **configuration(run)}
    # real steps summed over the copies (the training env's counter; departures make rounds shorter)
    return Trainer(model, vec_env, evaluate, lambda _: int(sum(vec_env.get_attr("real_steps"))),
                   len(eval_env.possible_agents), list(config.callbacks), info, save)  # fmt: skip


def build_shared(run: Run) -> Trainer:
    """Shared-policy PPO with T-PPO's settings (the zoo entry's PPO keys, MLP network)."""
    config, env_kwargs = resolved(run)

    def raw_env() -> Any:
        return make_env(run.task.env_id, env_kwargs, config.parallel_wrappers)

    def env_fn() -> Any:  # the training env: shared-team learns from the team reward
        return team_reward_env(raw_env(), run.task.team_reward) if run.method == "shared-team" else raw_env()

    # evaluated on the raw env's rewards, as every method (a team-reward env would count a summed
    # team reward once per agent), and without black death: it drops the infos of the last step
    # (SMAX's battle_won), and departed agents do not act in the raw env anyway
    wrappers = run.task.shared_wrappers
    if run.method == "shared-id" and "agent_indicator" not in wrappers:
        wrappers = (*wrappers, "agent_indicator")
    eval_env = homogenize(raw_env(), [w for w in wrappers if w != "black_death"])
    n_agents = len(eval_env.possible_agents)
    kwargs = dict(config.model_kwargs)
    kwargs.pop("rollout_buffer_class", None)
    kwargs.pop("rollout_buffer_kwargs", None)
    # n agents per real step: the per-sub-step discount and n_steps of T-PPO, per real step
    kwargs["gamma"] = float(kwargs.get("gamma", 0.99)) ** n_agents
    kwargs["gae_lambda"] = float(kwargs.get("gae_lambda", 0.95)) ** n_agents
    kwargs["n_steps"] = max(int(kwargs.get("n_steps", 2048)) // n_agents, 1)
    vec_env = VecMonitor(shared_policy_vec_env(env_fn, config.n_envs, wrappers,
                                               time_limits=run.method == "shared-bootstrap"))  # fmt: skip
    model = config.algo_class(env=vec_env, seed=run.seed, device="cpu", verbose=0, **kwargs)
    options = SequentialOptions(team_reward=cast(Any, run.task.team_reward))
    acts = {det: shared_policy_act(model, eval_env, masked=run.task.masked, deterministic=det) for det in (True, False)}

    def evaluate(n: int, deterministic: bool) -> tuple[list[float], list[int], float | None]:
        wins = WinRate()
        returns, lengths = play_episodes(eval_env, eval_env.possible_agents, acts[deterministic], options, n,
                                         EVAL_SEED, episode_end_callback=wins)  # fmt: skip
        return returns, lengths, wins.rate

    # T-PPO's own pieces stay with T-PPO: the shared route is SB3's PPO and its rollout buffer
    needed = tuple(getattr(config.model_kwargs.get("rollout_buffer_class"), "required_callbacks", ()))
    callbacks = [c for c in config.callbacks if not isinstance(c, needed)]
    info = {"algo": run.task.algo, "n_steps": kwargs["n_steps"], "gamma": kwargs["gamma"],
            "gae_lambda": kwargs["gae_lambda"], "wrappers": list(wrappers), **configuration(run)}  # fmt: skip
    # every slot steps once per real step
    return Trainer(model, vec_env, evaluate, lambda _: int(model.num_timesteps) // n_agents, n_agents, callbacks,
                   info)  # fmt: skip


def has_native_batch(task: Task) -> bool:
    """Whether ``seqmarl train`` steps the task's family as one native batch (VMAS, JaxMARL)."""
    return bool(NATIVE_BATCHES.get(task.env_id.partition("/")[0]))


def resolved(run: Run) -> tuple[Any, dict[str, Any]]:
    """The zoo config a method trains with (:func:`seqmarl_algo`'s overrides; the shared route takes the
    entry's PPO keys and its MLP network) and the env kwargs."""
    if run.method.startswith("shared"):
        written = entry_policy_kwargs(run.task.algo, run.task.env_id)
        network = {k: v for k, v in written.items() if k not in EXTRACTOR_KEYS}  # the entry's MLP
        return resolve_config(run.task.algo, run.task.env_id, {"policy_kwargs": network}, run.task.env_kwargs,
                              CONFIG)  # fmt: skip
    algo, overrides = seqmarl_algo(run)
    return resolve_config(algo, run.task.env_id, overrides, run.task.env_kwargs, CONFIG)


def configuration(run: Run) -> dict[str, str]:
    """What a run records of its configuration: the label of what ran and a short hash of what defines it
    (the YAML entry as merged with the method's overrides, env kwargs, budget, method): runs of one
    method that differ in it must not be pooled over seeds."""
    import hashlib

    config, env_kwargs = resolved(run)
    text = json.dumps([config.raw, env_kwargs, run.task.real_steps, run.method], sort_keys=True, default=str)
    return {"label": method_label(run.method, run.task),
            "config_fingerprint": hashlib.sha1(text.encode()).hexdigest()[:12]}


def train(run: Run, trainer: Trainer) -> dict[str, Any]:
    """Train to the task's real-step budget, recording the curve; the final evaluations."""
    curve = CurveCallback(run, trainer.evaluate, trainer.real_steps_of)
    wall, cpu = time.perf_counter(), time.process_time()
    trainer.model.learn(run.task.real_steps * trainer.n_agents, callback=[*trainer.callbacks, curve])
    # training alone: the curve's evaluations taken out
    result: dict[str, Any] = {"train_wall_s": time.perf_counter() - wall - curve.eval_wall,
                              "train_cpu_s": time.process_time() - cpu - curve.eval_cpu}  # fmt: skip
    real, timesteps = trainer.real_steps_of(curve), int(trainer.model.num_timesteps)
    evaluations, returns, lengths = final_evaluations(trainer.evaluate, run.task)
    run.record(timesteps, real, returns, lengths)
    result.update({"real_steps": int(real), "sub_steps": timesteps, **evaluations,
                   "curve_eval_wall_s": curve.eval_wall, "n_agents": trainer.n_agents, **trainer.info})  # fmt: skip
    trainer.vec_env.close()
    if run.method in ("tppo", "tppo-attention") and trainer.save is not None:  # the teachers of `distilled`
        run.path.mkdir(parents=True, exist_ok=True)
        trainer.save(run.path / "model.zip")
    return result


#: the timing of T-PPO on one env object per copy where the family has a native batch
OBJECTS = "tppo-env-objects"


def timing(task_name: str, repeats: int, rollouts: int) -> dict[str, Any]:
    """Wall time per real step of T-PPO (the zoo entry) vs the shared route, interleaved, medians.

    Both train ``rollouts`` rollouts per repeat (collection and update) after a warm-up rollout;
    repeats alternate between the two, so machine load falls on both alike.
    """
    task = TASKS[task_name]
    with TemporaryDirectory() as tmp:
        methods = dict.fromkeys(["tppo", zoo_method(task), "shared"])  # MLP, the zoo entry's
        trainers = {m: (build_seqmarl if m != "shared" else build_shared)(Run(Path(tmp), task_name, m, 0))
                    for m in methods}  # fmt: skip
        if has_native_batch(task):  # like for like: T-PPO stepping env objects, as the shared route does
            trainers[OBJECTS] = build_seqmarl(Run(Path(tmp), task_name, zoo_method(task), 0), native_batch=False)
        per_step: dict[str, list[float]] = {m: [] for m in trainers}
        for trainer in trainers.values():  # with the run's callbacks: their cost is the method's
            trainer.model.learn(trainer.model.n_steps * trainer.vec_env.num_envs, callback=trainer.callbacks)  # warm-up
        for _ in range(repeats):
            for method, trainer in trainers.items():
                model = trainer.model
                before = trainer.real_steps_of(None)
                start = time.perf_counter()
                model.learn(
                    rollouts * model.n_steps * trainer.vec_env.num_envs,
                    callback=trainer.callbacks,
                    reset_num_timesteps=False,
                )
                per_step[method].append((time.perf_counter() - start) / (trainer.real_steps_of(None) - before))
        for trainer in trainers.values():
            trainer.vec_env.close()
    medians = {m: float(np.median(v)) for m, v in per_step.items()}
    zoo = zoo_method(TASKS[task_name])
    return {"task": task_name, "method": zoo, "ms_per_real_step": {m: 1e3 * v for m, v in medians.items()},
            "runs_ms": {m: [1e3 * x for x in v] for m, v in per_step.items()},
            "ratio": medians[zoo] / medians["shared"], "ratio_mlp": medians["tppo"] / medians["shared"],
            # same stepping: both step one env object per copy; `ratio` is each on its best stepping
            "ratio_same_stepping": medians.get(OBJECTS, medians[zoo]) / medians["shared"],
            "native_batch": has_native_batch(task),
            "repeats": repeats, "rollouts": rollouts}  # fmt: skip


def zoo_method(task: Task) -> str:
    """The T-PPO method that is the task's shipped zoo entry (MLP, or the attention extractor)."""
    # read from the YAML alone: the family's package may not be installed where --report runs
    return "tppo-attention" if is_attention(entry_policy_kwargs(task.algo, task.env_id)) else "tppo"


def distill_tppo(run: Run, root: Path) -> dict[str, Any]:
    """Behaviour cloning of the zoo-entry T-PPO of the same seed (with the zoo entry's ``distill`` keys)."""
    teacher_run = Run(root, run.task_name, zoo_method(run.task), run.seed)
    if not teacher_run.done:
        raise FileNotFoundError(f"{teacher_run.path}: train the teacher first (--methods {teacher_run.method}).")
    teacher = json.loads((teacher_run.path / "result.json").read_text())
    config, env_kwargs = resolve_config(run.task.algo, run.task.env_id, None, run.task.env_kwargs, CONFIG)

    def env_fn() -> Any:
        return make_env(run.task.env_id, env_kwargs, config.parallel_wrappers)

    policy_in = JointPolicy.load(teacher_run.path / "model.zip", env=env_fn(), device="cpu")
    settings = {"n_samples": 20_000, **config.distill, "seed": run.seed, "progress_bar": False}
    wall, cpu = time.perf_counter(), time.process_time()
    policy = distill(policy_in, env_fn, **settings)
    distill_wall, distill_cpu = time.perf_counter() - wall, time.process_time() - cpu

    def evaluate(n: int, deterministic: bool) -> tuple[list[float], list[int], float | None]:
        wins = WinRate()
        returns, lengths = cast(tuple[list[float], list[int]], evaluate_decentralized(
            policy, env_fn(), n_eval_episodes=n, deterministic=deterministic, seed=EVAL_SEED,
            return_episode_rewards=True, episode_end_callback=wins))  # fmt: skip
        return returns, lengths, wins.rate

    evaluations, returns, lengths = final_evaluations(evaluate, run.task)
    run.record(teacher["sub_steps"], teacher["real_steps"], returns, lengths)
    return {"real_steps": teacher["real_steps"], **evaluations, "distill_wall_s": distill_wall,
            "distill_cpu_s": distill_cpu, "teacher": teacher_run.method,
            "agreement": float(getattr(policy.info, "agreement", np.nan)),
            "teacher_return_mean": teacher["return_mean"],
            "teacher_return_mean_stochastic": (teacher.get(STOCHASTIC) or {}).get("return_mean"),
            "settings": {k: str(v) for k, v in settings.items()}}  # fmt: skip


def random_return(task: Task, episodes: int) -> float:
    """Mean team return of uniform random (valid) actions: the floor of the normalised gaps."""
    env = homogenize(make_env(task.env_id, task.env_kwargs), ())
    rng = np.random.default_rng(0)

    def act(observations: Any, infos: Any, live: list[str]) -> dict[str, Any]:
        actions = {}
        for agent in live:
            space = env.action_space(agent)
            mask = (infos.get(agent) or {}).get("action_mask")
            if mask is not None and np.any(mask):
                actions[agent] = int(rng.choice(np.flatnonzero(mask)))
            else:
                space.seed(int(rng.integers(1 << 31)))
                actions[agent] = space.sample()
        return actions

    options = SequentialOptions(team_reward=cast(Any, task.team_reward))
    returns, _ = play_episodes(env, env.possible_agents, act, options, episodes, EVAL_SEED)
    return float(np.mean(returns))


def cached_random_return(folder: Path, task: Task) -> float | None:
    """:func:`random_return`, kept in ``<task folder>/random.json`` (SMAX's is computed in its own environment)."""
    cache = folder / "random.json"
    if cache.is_file():
        return float(json.loads(cache.read_text())["return_mean"])
    try:
        value = random_return(task, task.eval_episodes)
    except (ImportError, ValueError) as exc:  # the family's package is not in this environment
        print(f"{task.env_id}: no random baseline here ({exc}); run --report where the package is installed")
        return None
    cache.write_text(json.dumps({"return_mean": value, "episodes": task.eval_episodes, "seed": EVAL_SEED}))
    return value


def run_task(root: Path, task_name: str, methods: list[str], seeds: list[int]) -> None:
    task = TASKS[task_name]
    for seed in seeds:
        for method in methods:  # METHODS order: the teachers before `distilled`
            run = Run(root, task_name, method, seed)
            if run.done or (method == "tdqn" and (not task.discrete or task.masked)):
                continue  # DQN needs Discrete actions; SB3's DQN has no action masks
            if method == "tppo-paper" and not entry_deviations(task):
                continue  # the entry is the paper's T-PPO: the `tppo` runs are its runs
            if method == "distilled":
                result = distill_tppo(run, root)
            else:
                result = train(run, build_shared(run) if method.startswith("shared") else build_seqmarl(run))
            run.save(result)
            shown = {k: round(v, 3) if isinstance(v, float) else v for k, v in result.items()
                     if k in ("return_mean", "return_std", "win_rate", "train_wall_s", "real_steps")}  # fmt: skip
            shown["stochastic_mean"] = round(result[STOCHASTIC]["return_mean"], 3)
            print(f"{task_name:22} {method:15} seed {seed}: {shown}", flush=True)


def final_of(result: dict[str, Any], mode: str) -> dict[str, Any] | None:
    """A result.json's final evaluation of ``mode`` (``None``: the run predates sampled evaluations)."""
    return result if mode == "greedy" else result.get(STOCHASTIC)


def method_rows(folder: Path, mode: str, task: Task | None = None) -> dict[str, Any]:
    """Per method over seeds, of the ``mode`` final evaluations: mean, std, IQM and their 95 % CIs,
    win rate, time per real step; with ``task``, ``tppo-paper`` where the entry is the paper's T-PPO
    is the ``tppo`` row (the same runs)."""
    rows: dict[str, Any] = {}
    for method in METHODS:
        results = [json.loads(p.read_text()) for p in sorted((folder / method).glob("*/result.json"))]
        evaluations = [final_of(r, mode) for r in results]
        if not results or any(e is None for e in evaluations):
            continue
        finals = [e["return_mean"] for e in evaluations if e is not None]
        wins = [e["win_rate"] for e in evaluations if e is not None and e.get("win_rate") is not None]
        walls = [r["train_wall_s"] / r["real_steps"] for r in results if "train_wall_s" in r]
        cpus = [r["train_cpu_s"] for r in results if "train_cpu_s" in r]
        rows[method] = {"mean": float(np.mean(finals)), "std": float(np.std(finals)), "seeds": len(finals),
                        "per_seed": finals, "win_rate": float(np.mean(wins)) if wins else None,
                        "wall_ms_per_real_step": 1e3 * float(np.median(walls)) if walls else None,
                        "train_cpu_s": float(np.median(cpus)) if cpus else None,
                        "real_steps": results[0]["real_steps"], **seed_estimates(finals),
                        "labels": sorted({r.get("label", UNLABELLED) for r in results})}  # fmt: skip
        # one configuration per method: seeds of different settings or budgets (in the fingerprint) must
        # not be pooled; the real steps trained overshoot the budget by a few where rounds end late
        for key in ("label", "config_fingerprint"):
            found = {str(r.get(key, "none recorded")) for r in results}
            if len(found) > 1:
                raise ValueError(f"{folder / method}: its runs differ in {key} ({sorted(found)}); move the runs "
                                 "of the other configuration away.")  # fmt: skip
    # the paper's T-PPO is the shipped one where every shipped run recorded no addition
    if "tppo" in rows and "tppo-paper" not in rows and rows["tppo"]["labels"] == ["T-PPO"]:
        rows["tppo-paper"] = {**rows["tppo"], "same_runs_as": "tppo"}
    return rows


def improvements(rows: dict[str, Any], zoo: str) -> dict[str, Any]:
    """The zoo T-PPO's probability of improvement over every other trained method, and its verdict
    against the shared route (``improvement``, ``tppo_vs_shared``; empty without the zoo T-PPO)."""
    if zoo not in rows:
        return {}
    found = {m: probability_of_improvement(rows[zoo]["per_seed"], row["per_seed"]) for m, row in rows.items()
             if m not in (zoo, "distilled") and row.get("same_runs_as") != zoo}  # fmt: skip
    return {"improvement": found, **({"tppo_vs_shared": found["shared"]["verdict"]} if "shared" in found else {})}


def compare(folder: Path, rows: dict[str, Any], zoo: str, random: float | None, mode: str) -> dict[str, Any]:
    """The zoo T-PPO against every other trained method (probability of improvement and verdict,
    :data:`suite_stats.VERDICT_RULE`), the paper's T-PPO against the shared route, and the zoo
    T-PPO against its distilled students (gap)."""
    entry: dict[str, Any] = improvements(rows, zoo)
    if "tppo-paper" in rows and "shared" in rows:
        paper = probability_of_improvement(rows["tppo-paper"]["per_seed"], rows["shared"]["per_seed"])
        entry["tppo_paper_vs_shared"] = paper["verdict"]
        entry["tppo_paper_improvement_over_shared"] = paper
    if zoo in rows and "distilled" in rows:
        gap = rows[zoo]["mean"] - rows["distilled"]["mean"]
        span = rows[zoo]["mean"] - (random or 0.0)
        episodes = [r for p in sorted((folder / zoo).glob("*/result.json"))
                    for r in (final_of(json.loads(p.read_text()), mode) or {}).get("returns", [])]  # fmt: skip
        resolution = 2 * float(np.std(episodes) / np.sqrt(len(episodes))) if episodes else 0.0
        # normalised by T-PPO's gain over random: undefined where T-PPO is not above random by more
        # than two standard errors of its mean return (RWARE: one delivery in 15 episodes), where the
        # ratio would be noise
        entry["distill_gap"] = gap / span if random is not None and span > max(resolution, 1e-9) else None
        # paired: teacher and student play the same evaluation episodes (same seeds), so the
        # per-episode differences are free of the episodes' own spread
        pairs = []
        for seed_run in sorted((folder / "distilled").glob("*/result.json")):
            student = final_of(json.loads(seed_run.read_text()), mode)
            teacher_file = folder / zoo / seed_run.parent.name / "result.json"
            teacher = final_of(json.loads(teacher_file.read_text()), mode) if teacher_file.is_file() else None
            if student is not None and teacher is not None:
                pairs += list(np.subtract(teacher["returns"], student["returns"]))
        if pairs and entry["distill_gap"] is not None:
            entry["distill_gap_se"] = float(np.std(pairs) / np.sqrt(len(pairs)) / span)
    return entry


def restated(entry: dict[str, Any], task: Task) -> dict[str, Any]:
    """A kept task's entry (runs not under the log folder) with this report's statistics and labels,
    recomputed from its per-seed scores (the distillation gap and the curves stay as they were)."""
    views = [entry, *([entry["other"]] if "other" in entry else [])]
    zoo = entry.get("zoo_method", "tppo")
    for view in views:
        rows = view["methods"]
        for row in rows.values():
            row.update(seed_estimates(row["per_seed"]))
        view.update(improvements(rows, zoo))
    # labels as the runs recorded them; runs of an older report recorded none, and today's entry may
    # not be what they trained: they are named as such, and no paper column is made from them
    entry["labels"] = entry.get("labels") or dict.fromkeys(entry["methods"], UNLABELLED)
    return entry


def report(root: Path, out: Path, figures: Path, timing_file: Path) -> dict[str, Any]:
    """Gather the finished runs (and the interleaved timings, if measured): table, JSON, learning curves.

    Each task's entry holds its ``eval_policy``'s rows, verdict and distillation gap; ``other``
    holds the same for the other evaluation mode.
    """
    timings = json.loads(timing_file.read_text())["tasks"] if timing_file.is_file() else {}
    # a task whose runs are not under `root` keeps its entry of the report already in `out` (a task
    # rerun at another budget, or in another environment, does not erase the others), marked so
    previous = json.loads(out.read_text())["tasks"] if out.is_file() else {}
    from seqmarl.zoo.plots import plot_learning_curves

    table: dict[str, Any] = {}
    for task_name, task in TASKS.items():
        folder = root / task_name
        if not folder.is_dir():
            if task_name in previous:
                kept = {**previous[task_name], "runs": previous[task_name].get("runs", f"kept from {out}")}
                if task_name in timings:  # timed again since: the interleaved medians to report
                    kept["wall_ratio_tppo_over_shared"] = timings[task_name]["ratio"]
                    kept["timing"] = timings[task_name]
                table[task_name] = restated(kept, task)
            continue
        mode, other = task.eval_policy, "stochastic" if task.eval_policy == "greedy" else "greedy"
        rows = method_rows(folder, mode, task)
        entry: dict[str, Any] = {"env_id": task.env_id, "team_reward": task.team_reward, "eval_policy": mode,
                                 "labels": {m: method_label(m, task) for m in METHODS},  # updated from the runs
                                 "methods": rows, "shared_wrappers": list(task.shared_wrappers), "note": task.note,
                                 "runs": str(folder)}  # fmt: skip
        for method, row in rows.items():  # the label each run recorded (its zoo entry may have changed since)
            entry["labels"][method] = row["labels"][0]
        entry["random"] = cached_random_return(folder, task)
        zoo = entry["zoo_method"] = zoo_method(task)
        entry.update(compare(folder, rows, zoo, entry["random"], mode))
        other_rows = method_rows(folder, other, task)
        if zoo in other_rows:  # runs older than the sampled evaluations have only the greedy one
            entry["other"] = {"eval_policy": other, "methods": other_rows,
                              **compare(folder, other_rows, zoo, entry["random"], other)}  # fmt: skip
        if zoo in rows and "shared" in rows:
            t, s = rows[zoo], rows["shared"]
            if t["wall_ms_per_real_step"] and s["wall_ms_per_real_step"]:  # from the training runs: noisy
                entry["wall_ratio_in_runs"] = t["wall_ms_per_real_step"] / s["wall_ms_per_real_step"]
        if task_name in timings:  # interleaved, medians: the ratio to report
            entry["wall_ratio_tppo_over_shared"] = timings[task_name]["ratio"]
            entry["timing"] = timings[task_name]
        try:
            trained = [m for m in METHODS if m != "distilled" and (folder / m).is_dir()]  # distilled: one point
            figure = plot_learning_curves(folder, out=figures / f"{task_name}.png", algos=trained,
                                          title=f"{task_name}: {task.env_id} ({mode} evaluation)")  # fmt: skip
            entry["figure"] = str(figure)
        except ValueError as exc:
            entry["figure"] = f"none: {exc}"
        table[task_name] = entry
    print_table(table)
    out.parent.mkdir(parents=True, exist_ok=True)
    over_tasks = aggregate_over_tasks(table, figures)
    out.with_suffix(".md").write_text(headline_table(table, over_tasks))
    out.with_name(out.stem + "_diagnostics.md").write_text(markdown_table(table))
    write_csv(out.with_suffix(".csv"), headline_rows(table))  # the docs' results page reads both
    write_csv(out.with_name(out.stem + "_diagnostics.csv"), diagnostics_rows(table))
    meta = {"command": " ".join(["OMP_NUM_THREADS=1", "python", *sys.argv]), "python": platform.python_version(),
            "machine": platform.machine(), "verdict_rule": VERDICT_RULE,
            "real_steps": {k: next(iter(v["methods"].values()))["real_steps"]
                           for k, v in table.items() if v["methods"]}}  # fmt: skip
    out.write_text(json.dumps({"meta": meta, "tasks": table, "aggregate": over_tasks}, indent=2))
    print(f"wrote {out}")
    return table


#: the headline columns: the paper's T-PPO, T-PPO as shipped, the SB3 user's shared-policy route
HEADLINE = ("tppo-paper", "tppo", "shared")


def aggregate_over_tasks(table: dict[str, Any], figures: Path) -> dict[str, Any]:
    """rliable's aggregates of the headline methods over the tasks that have all of them.

    Scores are normalised per task from random (0) to the best headline method's mean (1); the
    seeds every method has on every task (the first ``k``) make the stratified bootstrap's runs.
    """
    tasks = [name for name, entry in table.items()
             if entry.get("random") is not None and all(m in entry["methods"] for m in HEADLINE)
             and max(entry["methods"][m]["mean"] for m in HEADLINE) > entry["random"]]  # fmt: skip
    left_out = [name for name in table if name not in tasks]  # no paper column, no random baseline, or none above it
    if not tasks:
        return {"tasks": [], "left_out": left_out, "note": "no task has every headline method above a random baseline"}
    seeds = min(len(table[t]["methods"][m]["per_seed"]) for t in tasks for m in HEADLINE)
    matrices: dict[str, np.ndarray] = {}
    for method in HEADLINE:
        columns = []
        for name in tasks:
            entry = table[name]
            best = max(entry["methods"][m]["mean"] for m in HEADLINE)
            columns.append(normalised(entry["methods"][method]["per_seed"][:seeds], entry["random"], best))
        matrices[method] = np.stack(columns, axis=1)
    labels = {"tppo-paper": "T-PPO (paper)", "tppo": "T-PPO as shipped", "shared": "shared PPO (SuperSuit)"}
    result: dict[str, Any] = {"tasks": tasks, "left_out": left_out, "seeds": seeds,
                              "normalisation": "random 0, best headline mean 1",
                              "methods": aggregate(matrices)}  # fmt: skip
    figure = figures / "aggregate.png"
    try:
        result["figure"] = str(plot_aggregate(matrices, labels, figure,
                                              f"{len(tasks)} tasks, {seeds} seeds each"))  # fmt: skip
    except ImportError as exc:  # matplotlib missing where --report runs
        result["figure"] = f"none: {exc}"
    return result


def _estimate_cell(row: dict[str, Any] | None, label: str | None = None) -> str:
    """``mean [95 % CI]`` over seeds (the seed count where it is below 5), ``-`` for no runs."""
    if row is None:
        return "-"
    ci = row.get("mean_ci")
    cell = f"{row['mean']:.3g}" + (f" [{ci[0]:.3g}, {ci[1]:.3g}]" if ci else f" ± {row['std']:.2g}")
    if row.get("win_rate") is not None:
        cell += f", {100 * row['win_rate']:.0f} % won"
    if row["seeds"] < 5:
        cell += f" ({row['seeds']} seed{'s' if row['seeds'] > 1 else ''})"
    if row.get("same_runs_as"):
        cell = "= T-PPO as shipped"
    return cell + (f" ({label})" if label else "")


Table = tuple[list[str], list[list[str]]]


def headline_rows(table: dict[str, Any]) -> Table:
    """The README's table: task, budget, random, the three headline methods, the verdict (rliable CIs)."""
    header = ["task (evaluation)", "real steps", "random", "T-PPO (paper)", "T-PPO as shipped",
              "shared PPO (SuperSuit)", "shipped vs shared: P(improvement) [95 % CI]"]  # fmt: skip
    lines = []
    for name, entry in table.items():
        rows = entry["methods"]
        real = next(iter(rows.values()))["real_steps"] if rows else 0
        rand = "-" if entry.get("random") is None else f"{entry['random']:.3g}"
        zoo = entry.get("zoo_method", "tppo")  # the method the verdict compares
        shipped = entry.get("labels", {}).get(zoo, "T-PPO")
        added = shipped.removeprefix("T-PPO + ") if shipped.startswith("T-PPO + ") else (
            None if shipped == "T-PPO" else shipped)  # fmt: skip
        improvement = entry.get("improvement", {}).get("shared")
        verdict_cell = "-" if improvement is None else (
            f"**{improvement['verdict']}**: {improvement['p']:.2f} [{improvement['ci'][0]:.2f}, "
            f"{improvement['ci'][1]:.2f}]")  # fmt: skip
        lines.append([f"{name} ({entry.get('eval_policy', 'greedy')})", f"{real:,}", rand,
                      _estimate_cell(rows.get("tppo-paper")),
                      _estimate_cell(rows.get(zoo), added and (added if added == UNLABELLED else "+ " + added)),
                      _estimate_cell(rows.get("shared")), verdict_cell])  # fmt: skip
    return header, lines


def headline_notes(over_tasks: dict[str, Any]) -> list[str]:
    """What the headline table's cells and verdicts mean, and the aggregate over tasks."""
    notes = [VERDICT_RULE, "Cells: mean over seeds [95 % bootstrap CI of the mean] (rliable); the IQMs and every "
             "method's row are in the JSON and in the diagnostics table."]  # fmt: skip
    methods = over_tasks.get("methods")
    if methods:
        notes.append(f"Over {len(over_tasks['tasks'])} tasks ({', '.join(over_tasks['tasks'])}; "
                     f"{over_tasks['seeds']} seeds each, normalised random 0 "
                     "-> best headline mean 1), IQM [95 % CI]: " + "; ".join(
                         f"{m}: {v['iqm']['point']:.2f} [{v['iqm']['ci'][0]:.2f}, {v['iqm']['ci'][1]:.2f}]"
                         for m, v in methods.items()))  # fmt: skip
    return notes


def render_markdown(rows: Table, notes: list[str]) -> str:
    header, lines = rows
    out = ["| " + " | ".join(header) + " |", "|---" * len(header) + "|"]
    out += ["| " + " | ".join(line) + " |" for line in lines]
    return "\n".join([*out, "", *notes]) + "\n"


def write_csv(path: Path, rows: Table) -> None:
    """The table as CSV, for the docs' ``csv-table`` (cells keep their reST-compatible ``**bold**``)."""
    import csv

    with path.open("w", newline="") as handle:
        writer = csv.writer(handle)
        writer.writerow(rows[0])
        writer.writerows(rows[1])


def headline_table(table: dict[str, Any], over_tasks: dict[str, Any]) -> str:
    """:func:`headline_rows` in markdown, with :func:`headline_notes`."""
    return render_markdown(headline_rows(table), headline_notes(over_tasks))


def diagnostics_rows(table: dict[str, Any]) -> Table:
    """The diagnostics table (docs): every method, mean ± std and IQM over seeds, verdict, gap, wall ratios.

    One line per task in its reported evaluation mode, and one below it in the other mode where
    it was measured (in italics). The cell of T-PPO as shipped names what its entry adds.
    """
    header = ["task", "evaluation", "real steps", "random",
              *["T-PPO as shipped" if m == "tppo" else METHOD_NAMES[m] for m in METHODS],
              "shipped vs shared", "distilled gap", "wall ratio (same stepping / best stepping)"]  # fmt: skip
    lines: list[list[str]] = []
    for task_name, entry in table.items():
        real = next(iter(entry["methods"].values()))["real_steps"] if entry["methods"] else 0
        rand = "-" if entry["random"] is None else f"{entry['random']:.3g}"
        views = [(entry, task_name, wall_ratio_cell(entry))]
        if "other" in entry:
            views.append((entry["other"], f"*{task_name}*", ""))
        for view, label, ratio_cell in views:
            cells = []
            for method in METHODS:
                row = view["methods"].get(method)
                cell = "-" if row is None else f"{row['mean']:.3g} ± {row['std']:.2g}"
                if row is not None and row.get("iqm") is not None:
                    cell += f", IQM {row['iqm']:.3g}"
                if row is not None and row["win_rate"] is not None:
                    cell += f" ({100 * row['win_rate']:.0f} % won)"
                if row is not None:
                    cell += f" ({row['seeds']} seed{'s' if row['seeds'] > 1 else ''})"
                if row is not None and row.get("same_runs_as"):
                    cell = "= T-PPO as shipped"
                if row is not None and method == "tppo" and entry.get("labels", {}).get("tppo", "T-PPO") != "T-PPO":
                    cell += f" ({entry['labels']['tppo']})"
                cells.append(cell)
            gap = view.get("distill_gap")
            gap_cell = "-" if gap is None else (f"{100 * gap:.1f} %" + (
                f" ± {100 * view['distill_gap_se']:.1f}" if "distill_gap_se" in view else ""))  # fmt: skip
            lines.append([label, view.get("eval_policy", "greedy"), f"{real:,}", rand, *cells,
                          view.get("tppo_vs_shared", "-"), gap_cell, ratio_cell])  # fmt: skip
    return header, lines


def markdown_table(table: dict[str, Any]) -> str:
    """:func:`diagnostics_rows` in markdown, with the verdict rule."""
    return render_markdown(diagnostics_rows(table), [VERDICT_RULE])


def wall_ratio_cell(entry: dict[str, Any]) -> str:
    """T-PPO's wall time per real step over the shared route's: stepping the same env objects, and each
    on its best stepping (T-PPO on the family's native batch where it has one), from ``--timing``."""
    timing = entry.get("timing") or {}
    same, best = timing.get("ratio_same_stepping"), timing.get("ratio")
    if same is None and best is None:
        ratio = entry.get("wall_ratio_in_runs")
        return "-" if ratio is None else f"{ratio:.2f} (in the runs)"
    if same is None and timing.get("native_batch") is not False:  # timed before both were measured
        return f"{best:.2f} (best stepping; same stepping not measured)"
    if same is None or abs(same - best) < 1e-12:
        return f"{best:.2f} (both)"
    return f"{same:.2f} / {best:.2f}"


def print_table(table: dict[str, Any]) -> None:
    print(f"{'task':22} {'random':>8} " + " ".join(f"{m:>16}" for m in METHODS) + "  T-PPO vs shared  wall ratio")
    for task_name, entry in table.items():
        cells = []
        for method in METHODS:
            row = entry["methods"].get(method)
            cells.append(f"{row['mean']:>8.3f}±{row['std']:<7.3f}" if row else f"{'-':>16}")
        ratio = entry.get("wall_ratio_tppo_over_shared", entry.get("wall_ratio_in_runs"))
        tail = f"  {entry.get('tppo_vs_shared', '-'):>15}  " + (f"{ratio:.2f}" if ratio else "-")
        rand = "-" if entry["random"] is None else f"{entry['random']:.3f}"
        print(f"{task_name:22} {rand:>8} " + " ".join(cells) + tail)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--tasks", nargs="+", default=list(TASKS), choices=list(TASKS))
    parser.add_argument("--methods", nargs="+", default=list(METHODS), choices=list(METHODS))
    parser.add_argument("--seeds", nargs="+", type=int, default=[0, 1, 2])
    parser.add_argument("--scale", type=float, default=1.0, help="multiply every task's real-step budget")
    parser.add_argument("--log-folder", type=Path, default=Path("logs/suite"))
    parser.add_argument("--report", action="store_true", help="only gather the finished runs")
    parser.add_argument("--conf", type=Path, default=None,
                        help="zoo YAML file or folder (as seqmarl train -conf), e.g. an optuna study's "
                             "best_hyperparams.yml; default: seqmarl's zoo_configs")  # fmt: skip
    parser.add_argument(
        "--timing",
        action="store_true",
        help="only time T-PPO vs the shared route per real step (interleaved; writes --timing-out)",
    )
    parser.add_argument("--timing-repeats", type=int, default=5)
    parser.add_argument("--timing-rollouts", type=int, default=2)
    parser.add_argument(
        "--timing-out", type=Path, default=None, help="default benchmarks/results/suite_timing.json (read by --report)"
    )
    parser.add_argument("--out", type=Path, default=Path("benchmarks/results/suite.json"))
    parser.add_argument("--figures", type=Path, default=Path("benchmarks/results/suite"))
    args = parser.parse_args()
    global CONFIG
    CONFIG = args.conf
    if args.scale != 1.0:
        for name, task in list(TASKS.items()):
            TASKS[name] = Task(**{**task.__dict__, "real_steps": max(int(task.real_steps * args.scale), 1)})
    timing_out = args.timing_out or args.out.with_name(args.out.stem + "_timing.json")
    if args.report:
        report(args.log_folder, args.out, args.figures, timing_out)
        return
    if args.timing:
        rows = json.loads(timing_out.read_text())["tasks"] if timing_out.is_file() else {}
        for task_name in args.tasks:
            rows[task_name] = timing(task_name, args.timing_repeats, args.timing_rollouts)
            shown = {m: round(v, 3) for m, v in rows[task_name]["ms_per_real_step"].items()}
            print(f"{task_name:22} ms per real step {shown}  ratio {rows[task_name]['ratio']:.2f}", flush=True)
            timing_out.write_text(json.dumps({"meta": {"command": " ".join(["OMP_NUM_THREADS=1", "python", *sys.argv])},
                                              "tasks": rows}, indent=2))  # fmt: skip
        return
    warnings.filterwarnings("ignore", category=UserWarning)
    methods = [m for m in METHODS if m in args.methods]
    for task_name in args.tasks:
        run_task(args.log_folder, task_name, methods, args.seeds)


if __name__ == "__main__":
    main()
