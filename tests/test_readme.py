"""The README's library example runs as written (docs must not drift from the code)."""

import re
from pathlib import Path

README = Path(__file__).resolve().parents[1] / "README.md"


def test_readme_composition_example_runs():
    block = re.findall(r"```python\n(.*?)```", README.read_text(), re.S)[0]
    scope: dict = {}
    exec(compile(block, str(README), "exec"), scope)  # noqa: S102
    collector, loss = scope["collector"], scope["loss"]
    try:
        batch = next(iter(collector))
    finally:
        collector.shutdown()
    out = loss(batch.reshape(-1))
    total = sum(v for k, v in out.items() if k.startswith("loss_"))
    total.backward()
    assert ("cox", "shift_norm") in batch.keys(True)
    assert batch["next", "cox_delta"].shape == batch["next", "reward"].shape
