"""The README's quickstart code runs as written (with a shorter training budget)."""

import re
from pathlib import Path

README = Path(__file__).resolve().parents[1] / "README.md"


def test_quickstart_snippets_run():
    text = README.read_text()
    quickstart = text[text.index("## Quickstart") : text.index("## Fast sampling")]
    blocks = re.findall(r"```python\n(.*?)```", quickstart, flags=re.S)
    assert len(blocks) == 2, "the quickstart has a training snippet and an execution snippet"
    code = "\n".join(blocks).replace("model.learn(20_000)", "model.learn(256)")
    namespace: dict = {}
    exec(compile(code, str(README), "exec"), namespace)
    assert sorted(namespace["actions"]) == ["agent_0", "agent_1", "agent_2"]
    assert namespace["mean"] < 0  # simple_spread's team return is a negative distance cost
