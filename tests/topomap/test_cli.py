from __future__ import annotations

import re
import shlex
from pathlib import Path

import pytest

from topomap.cli import DEPRECATED_NAMES, _commands, main
from topomap.store import Store

REPO = Path(__file__).resolve().parents[2]
_EXAMPLE = re.compile(r"`+(topomap [^`]+?)`+")
_OPTION = re.compile(r"(?<![\w-])(--[a-z0-9][\w.-]*)")


def _render_help(words: list[str], capsys: pytest.CaptureFixture[str]) -> str:
    with pytest.raises(SystemExit) as done:
        main([*words, "--help"])
    assert done.value.code == 0, words
    return capsys.readouterr().out


def _options(help_text: str) -> set[str]:
    """Every option the rendered help lists (lines of the option tables start with '-')."""
    found = {"--help"}
    for line in help_text.splitlines():
        if line.strip().startswith("-"):
            found.update(_OPTION.findall(line.strip().split("  ")[0]))
    return found


def _examples(doc: str) -> list[str]:
    """Example command lines of a docstring: indented `topomap ...` lines (with their
    continuation lines) and `topomap ...` in backticks."""
    found = [" ".join(m.group(1).split()) for m in _EXAMPLE.finditer(doc)]
    lines = doc.splitlines()
    for k, line in enumerate(lines):
        if not line.strip().startswith("topomap "):
            continue
        indent = len(line) - len(line.lstrip())
        parts = [line.strip()]
        for more in lines[k + 1 :]:
            if not more.strip() or len(more) - len(more.lstrip()) <= indent:
                break
            parts.append(more.strip())
        found.append(" ".join(parts))
    return found


def _check_example(example: str, commands: set[str], options: dict[str, set[str]]) -> str | None:
    """What is wrong with one example line, or None."""
    text = re.split(r"\s+[#(]", example)[0]  # drop a trailing comment: "# ...", "(one line)"
    words = [w.strip("[]") for w in shlex.split(text.replace("\\", " "), posix=True)]
    words = [w for w in words if w and w != "..."][1:]
    while words and words[0] in ("-v", "-q"):
        words.pop(0)
    if not words or words[0] in ("--help", "-h"):
        return None
    if len(words) > 1 and f"{words[0]}.{words[1]}" in commands:
        name, rest = f"{words[0]}.{words[1]}", words[2:]
    elif words[0] in commands:
        name, rest = words[0], words[1:]
    else:
        return f"{example!r} names no command"
    unknown = sorted(
        {w.split("=")[0].rstrip(",.;:)") for w in rest if w.startswith("--")} - options[name]
    )
    if unknown:
        return f"{example!r}: `topomap {name.replace('.', ' ')}` has no option {unknown}"
    return None


def test_every_command_renders_help_and_its_examples_name_real_commands_and_options(
    capsys: pytest.CaptureFixture[str],
) -> None:
    loaders = _commands()
    options: dict[str, set[str]] = {}
    for name in loaders:
        text = _render_help(name.split("."), capsys)
        assert f"usage: topomap {name.replace('.', ' ')}" in text
        options[name] = _options(text)
    assert {"--db", "--robot", "--no-images", "--json", "--camera"} <= options["ingest"]
    assert {"--train.epochs", "--policy.no-freeze-backbone"} <= options["train.bc"]
    problems = []
    examples = 0
    for name, load in loaders.items():
        for example in _examples(load().__doc__ or ""):
            examples += 1
            if (problem := _check_example(example, set(loaders), options)) is not None:
                problems.append(f"topomap {name.replace('.', ' ')}: {problem}")
    assert not problems, "\n".join(problems)
    assert examples > 2 * len(loaders)


def test_readme_command_lines_name_real_commands_and_options(
    capsys: pytest.CaptureFixture[str],
) -> None:
    loaders = _commands()
    blocks = re.findall(r"```bash\n(.*?)```", (REPO / "README.md").read_text(), re.DOTALL)
    lines = [line for block in blocks for line in block.splitlines() if line.startswith("topomap ")]
    assert len(lines) >= 5
    options = {}
    for line in lines:
        words = line.split()
        name = f"{words[1]}.{words[2]}" if f"{words[1]}.{words[2]}" in loaders else words[1]
        if name in loaders and name not in options:
            options[name] = _options(_render_help(name.split("."), capsys))
    problems = [p for line in lines if (p := _check_example(line, set(loaders), options))]
    assert not problems, "\n".join(problems)


def test_old_spellings_still_work_and_name_the_new_one_on_stderr(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    db = tmp_path / "s.sqlite"
    Store.open(db).close()
    assert main(["db-upgrade", "--db", str(db)]) == 0
    err = capsys.readouterr().err
    assert "topomap db-upgrade is deprecated" in err and "use `topomap db upgrade`" in err
    assert main(["import-folder", str(tmp_path), "--db", str(db)]) == 2  # no map.json there
    assert "use `topomap import folder`" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["import-labels", "--help"])
    done = capsys.readouterr()
    assert "use `topomap import labels`" in done.err and "usage: topomap import labels" in done.out
    loaders = _commands()
    assert all(new in loaders and old not in loaders for old, new in DEPRECATED_NAMES.items())
    assert main(["import"]) == 2
    assert "choose one of ['folder', 'labels']" in capsys.readouterr().err


def test_unknown_command_and_help(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["--help"]) == 0
    out = capsys.readouterr().out
    assert "export geojson" in out and "import folder" in out and "db upgrade" in out
    assert "import-folder" not in out  # a deprecated spelling is not advertised
    assert main(["frobnicate"]) == 2
    assert main(["export"]) == 2


@pytest.mark.slow  # a subprocess: seconds of imports
def test_help_into_a_pipe_closed_early_exits_quietly() -> None:
    # `topomap ingest --help | head -1`: the reader leaves after a line; no BrokenPipe traceback.
    import os
    import subprocess
    import sys

    env = dict(os.environ, PYTHONPATH=str(REPO), COLUMNS="80")
    child = subprocess.Popen(
        [sys.executable, "-m", "topomap.cli", "ingest", "--help"],
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        bufsize=0,
    )
    assert child.stdout is not None and child.stderr is not None
    assert child.stdout.read(1)
    child.stdout.close()
    stderr = child.stderr.read().decode()
    assert child.wait(timeout=60) == 0, stderr
    assert "Traceback" not in stderr
