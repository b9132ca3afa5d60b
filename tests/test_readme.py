"""README's Quick start is what CI runs: its second line is exactly .ci/run's last command."""

from pathlib import Path

ROOT = Path(__file__).parents[1]


def quick_start_lines():
    text = (ROOT / "README.md").read_text(encoding="utf-8")
    section = text.split("\n## Quick start\n", 1)[1].split("\n## ", 1)[0]
    block = section.split("```", 2)[1]
    return [line for line in block.splitlines()[1:] if line.strip()]  # [0]: the fence's language tag


def last_command(script: str):
    lines = [line.strip() for line in script.splitlines()]
    return [line for line in lines if line and not line.startswith("#")][-1]


def test_quick_start_has_two_lines_and_ci_runs_the_second():
    lines = quick_start_lines()
    assert len(lines) == 2, lines
    assert lines[0].endswith("jaxbed run")
    assert lines[1] == last_command((ROOT / ".ci" / "run").read_text(encoding="utf-8"))
