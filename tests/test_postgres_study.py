"""Many workers on one PostgreSQL study (runs when ``SEQMARL_POSTGRES_URL`` names a server).

``.ci/run`` starts a throw-away server with ``.ci/postgres.sh`` and sets the variable; locally:

    url=$(.ci/postgres.sh start /tmp/seqmarl-pg)
    SEQMARL_POSTGRES_URL=$url python -m pytest tests/test_postgres_study.py
"""

import os
import signal
import subprocess
import sys
import time
import uuid

import optuna
import pytest
from optuna.trial import TrialState

URL = os.environ.get("SEQMARL_POSTGRES_URL")
pytestmark = pytest.mark.skipif(URL is None, reason="SEQMARL_POSTGRES_URL is not set (see .ci/postgres.sh)")


def worker(study_name, n_trials, cwd, n_timesteps=512, heartbeat=1):
    """One optimization worker: the same command a user runs on each machine."""
    args = [
        sys.executable,
        "-m",
        "seqmarl",
        "train",
        "--algo",
        "ppo",
        "--env",
        "matrix-climbing",
        "-optimize",
        "--storage",
        URL,
        "--study-name",
        study_name,
        "--n-trials",
        str(n_trials),
        "-n",
        str(n_timesteps),
        "--n-evaluations",
        "2",
        "--eval-episodes",
        "1",
        "--sampler",
        "random",
        "--pruner",
        "none",
        "--heartbeat-interval",
        str(heartbeat),
        "-f",
        str(cwd / "logs"),
    ]
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    return subprocess.Popen(args, cwd=cwd, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


_storage = None


def storage():
    """One storage (one connection pool) for all of the test's reads.

    A storage built from the URL per read opens a pool per read; the polling loop below would
    exhaust the server's ``max_connections``.
    """
    global _storage
    if _storage is None:
        _storage = optuna.storages.RDBStorage(URL)
    return _storage


def trials(study_name):
    return optuna.load_study(study_name=study_name, storage=storage()).get_trials(deepcopy=False)


def test_two_workers_at_once_share_one_study(tmp_path):
    name = f"two-{uuid.uuid4().hex[:8]}"
    workers = [worker(name, 3, tmp_path) for _ in range(2)]
    for process in workers:
        _, err = process.communicate(timeout=300)
        assert process.returncode == 0, err
    finished = trials(name)
    assert len(finished) == 6  # 3 + 3: no trial lost ...
    assert sorted(t.number for t in finished) == list(range(6))  # ... or duplicated
    assert {t.state for t in finished} == {TrialState.COMPLETE}
    assert len({t._trial_id for t in finished}) == 6


def test_a_killed_worker_leaves_the_study_intact_and_resumable(tmp_path):
    name = f"kill-{uuid.uuid4().hex[:8]}"
    process = worker(name, 50, tmp_path, n_timesteps=3072)
    try:
        deadline = time.monotonic() + 240
        while time.monotonic() < deadline:  # wait for 2 completed trials and one running
            listed = trials(name) if _exists(name) else []
            done = [t for t in listed if t.state == TrialState.COMPLETE]
            # the running trial must be training (it reported an evaluation), so it has sampled all
            # its settings: killed while it samples, it holds part of them, which its retry cannot match
            training = bool(listed) and bool(listed[-1].intermediate_values)
            if len(done) >= 2 and listed[-1].state == TrialState.RUNNING and training:
                break
            time.sleep(0.2)
        else:
            pytest.fail("the worker did not complete 2 trials in time")
        before = {t.number: t.value for t in trials(name) if t.state == TrialState.COMPLETE}
    finally:
        process.send_signal(signal.SIGKILL)
        process.communicate()
    after_kill = trials(name)
    assert {t.number: t.value for t in after_kill if t.state == TrialState.COMPLETE} == before
    (running,) = [t for t in after_kill if t.state == TrialState.RUNNING]  # the killed trial

    time.sleep(3)  # > 2 heartbeats: the dead worker's trial is now stale
    resumed = worker(name, 2, tmp_path)
    _, err = resumed.communicate(timeout=300)
    assert resumed.returncode == 0, err
    final = {t.number: t for t in trials(name)}
    assert final[running.number].state == TrialState.FAIL  # marked failed by the next worker...
    retried = [t for t in final.values() if t.system_attrs.get("failed_trial") == running.number]
    assert len(retried) == 1 and retried[0].state == TrialState.COMPLETE  # ... and its settings retried
    assert retried[0].params == running.params
    assert {n: t.value for n, t in final.items() if n in before} == before
    assert sum(t.state == TrialState.COMPLETE for t in final.values()) == len(before) + 2


def _exists(name):
    return name in {s.study_name for s in optuna.get_all_study_summaries(storage=storage())}
