"""The README's quickstart code runs as written (with a shorter training budget)."""

import re
from pathlib import Path

import numpy as np

README = Path(__file__).resolve().parents[1] / "README.md"


def test_quickstart_snippets_run(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)  # the snippet saves a policy in the current folder
    text = README.read_text()
    start = text.index("## Quickstart")
    quickstart = text[start : text.index("\n## ", start + 1)]
    blocks = re.findall(r"```python\n(.*?)```", quickstart, flags=re.S)
    assert len(blocks) == 2, "the quickstart has a training snippet and an execution snippet"
    code = "\n".join(blocks).replace("model.learn(20_000)", "model.learn(256)")
    namespace: dict = {}
    exec(compile(code, str(README), "exec"), namespace)
    assert sorted(namespace["actions"]) == ["agent_0", "agent_1", "agent_2"]
    assert namespace["mean"] < 0  # simple_spread's team return is a negative distance cost
    assert (tmp_path / "spread_policy.zip").is_file()
    loaded = namespace["policy"]  # the snippet's last line loads the saved policy back
    again = loaded.predict(namespace["observations"], infos=namespace["infos"])
    assert {a: int(np.asarray(v)) for a, v in again.items()} == {a: int(v) for a, v in namespace["actions"].items()}


def _table_rows(text: str, header_start: str) -> list[str]:
    lines = text.splitlines()
    start = next(i for i, line in enumerate(lines) if line.startswith(header_start))
    end = next((i for i in range(start, len(lines)) if not lines[i].startswith("|")), len(lines))
    return lines[start:end]


def test_the_readme_tables_are_the_reports():
    """The README's results tables are copies of what the benchmark reports wrote (no hand edits)."""
    text = README.read_text()
    results = README.parent / "benchmarks" / "results"
    for report, header in (
        ("suite.md", "| task (evaluation) | real steps | random |"),
        ("benchmarl_vmas.md", "| task | frames | random |"),
    ):
        rows = _table_rows(text, header)
        assert rows == _table_rows((results / report).read_text(), header), f"README's table differs from {report}"
