"""The documents say only what the repository holds: README.md, CONTRIBUTING.md and
benchmarks/README.md.

Which strings are paths (the rule):

* every Markdown link or image target ``[..](target)`` that is not a URL (``scheme:``) or an
  anchor (``#..``), relative to the document's folder;
* every token of inline code (``...``) or of a fenced code block whose first path component
  is a top-level entry of the repository (``es_impedance/``, ``examples/``, ``tests/``, ...),
  relative to the repository root; in a document below the root (benchmarks/README.md), also
  a bare file name with an extension (``bench_cem.py``), relative to its folder.

A trailing ``:NAME`` / ``::test`` (a name inside the file) is dropped. Not paths, skipped:
output paths that the documented commands write (first components ``out/``, ``runs/``,
``fits/``, or under ``experiments/runs/`` and ``experiments/runs_quick/``: OUTPUT_PREFIXES),
templates with a placeholder (``<..>``, ``{..}``), and gymnasium ids (``es_impedance/Name-vN``).
A path with ``*`` must match at least one file. Every other path must exist.

Commands: every ``es-impedance <subcommand>`` the README's code names is a subcommand of the real
parser, and every ``--flag`` written with ``es-impedance train/eval/new/fit-demos`` in the
README's code (fenced blocks and inline code) is an option of that subcommand's parser.
"""

from __future__ import annotations

import argparse
import glob
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
DOCUMENTS = ("README.md", "CONTRIBUTING.md", "benchmarks/README.md")
OUTPUT_PREFIXES = ("out/", "runs/", "fits/", "experiments/runs/", "experiments/runs_quick/")
CHECKED_COMMANDS = ("train", "eval", "new", "fit-demos")

FENCE = re.compile(r"^```[^\n]*\n(.*?)^```", re.S | re.M)
INLINE = re.compile(r"`([^`]+)`")
LINK = re.compile(r"!?\[[^\]]*\]\(([^)\s]+)\)")


def code_spans(text: str) -> list[str]:
    """The fenced code blocks, then the inline code spans outside them."""
    blocks = FENCE.findall(text)
    rest = FENCE.sub("", text)
    return blocks + INLINE.findall(rest)


def top_level_entries() -> set[str]:
    return {p.name for p in ROOT.iterdir() if not p.name.startswith(".") or p.name == ".ci"} - {"out", "runs", "fits"}


def referenced_paths(doc: str, text: str) -> list[tuple[str, Path]]:
    """(as written, resolved path) for every string of ``text`` that the module's rule calls
    a path, output paths and templates left out."""
    folder = (ROOT / doc).parent
    top = top_level_entries()
    found: list[tuple[str, Path]] = []
    for target in LINK.findall(text):
        if re.match(r"^[a-zA-Z][\w+.-]*:", target) or target.startswith("#"):
            continue
        found.append((target, folder / target.split("#")[0]))
    for span in code_spans(text):
        for token in re.split(r"[\s\"'(),;=\[\]|]+", span):
            token = token.strip(".").split("::")[0].split(":")[0] if token not in (".", "..") else token
            if not token:
                continue
            first = token.split("/")[0]
            if "/" in token and first in top:
                found.append((token, ROOT / token))
            elif doc != "README.md" and "/" not in token and re.fullmatch(r"[\w.-]+\.(py|md|json|png|csv)", token) \
                    and (folder / token).parent == folder and folder != ROOT:
                found.append((token, folder / token))
    kept = []
    for written, path in found:
        rel = path.resolve().relative_to(ROOT.resolve()).as_posix() if path.resolve().is_relative_to(ROOT.resolve()) \
            else written
        if rel.startswith(OUTPUT_PREFIXES) or rel in {p.rstrip("/") for p in OUTPUT_PREFIXES}:
            continue
        if re.search(r"[<{]", written) or re.fullmatch(r"es_impedance/\w+-v\d+", written):
            continue
        kept.append((written, path))
    return kept


def missing_paths(doc: str, text: str) -> list[str]:
    out = []
    for written, path in referenced_paths(doc, text):
        ok = bool(glob.glob(str(path))) if "*" in written else path.exists()
        if not ok:
            out.append(written)
    return sorted(set(out))


@pytest.mark.parametrize("doc", DOCUMENTS)
def test_every_path_a_document_references_exists(doc):
    text = (ROOT / doc).read_text()
    paths = referenced_paths(doc, text)
    assert len(paths) >= 3, f"{doc}: the rule found almost no paths ({paths}): is the extraction broken?"
    assert missing_paths(doc, text) == [], f"{doc} references paths the repository does not hold"


def test_the_path_check_fails_on_a_wrong_path():
    """The rule above catches a missing image, a missing link and a missing code path, and
    skips output paths and templates."""
    text = ("![fig](examples/figures/not_there.png) see [this](experiments/NOPE.md)\n"
            "```bash\npython examples/not_an_example.py --out out/x.png\nes-impedance eval runs/block\n```\n"
            "`verify/checks_<family>.py` `es_impedance/PegInHole-v0` `tests/test_docs.py::test_x` `tests/no_*.py`\n")
    assert missing_paths("README.md", text) == sorted(["examples/figures/not_there.png", "experiments/NOPE.md",
                                                       "examples/not_an_example.py", "tests/no_*.py"])


def _parser():
    from es_impedance.cli import build_parser

    return build_parser()


def _subparsers(parser: argparse.ArgumentParser) -> dict[str, argparse.ArgumentParser]:
    action = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    return dict(action.choices)


def commands_in(text: str) -> list[tuple[str, list[str]]]:
    """(subcommand, its --flags) for every ``es-impedance SUB ...`` in the text's code, a
    command running to the end of its line (or on past a trailing backslash)."""
    out = []
    for span in code_spans(text):
        span = re.sub(r"\\\n", " ", span)
        for line in span.splitlines():
            for m in re.finditer(r"es-impedance\s+([a-z][\w-]*)(.*?)(?=es-impedance\s|$)", line):
                flags = re.findall(r"(?<![\w-])(--[a-z][\w-]*)", m.group(2))
                out.append((m.group(1), flags))
    return out


def test_every_subcommand_and_flag_the_readme_shows_is_real():
    subs = _subparsers(_parser())
    text = (ROOT / "README.md").read_text()
    named = {sub for sub, _ in commands_in(text)}
    assert named, "no es-impedance commands found in the README"
    assert named - set(subs) == set(), f"the README names subcommands that do not exist: {named - set(subs)}"
    bad = []
    seen = 0
    for sub, flags in commands_in(text):
        if sub not in CHECKED_COMMANDS:
            continue
        options = set(subs[sub]._option_string_actions)
        seen += len(flags)
        bad += [f"es-impedance {sub} {f}" for f in flags if f not in options]
    assert seen >= 10, f"only {seen} flags found: is the extraction broken?"
    assert bad == [], f"flags the parsers do not accept: {bad}"


def test_the_flag_check_fails_on_a_wrong_flag():
    text = "```bash\nes-impedance train peg --seed 0 --no-such-flag 3 \\\n  --out runs/x\n```\n`es-impedance new --dims 3`"
    subs = _subparsers(_parser())
    bad = [(s, f) for s, flags in commands_in(text) for f in flags if f not in subs[s]._option_string_actions]
    assert bad == [("train", "--no-such-flag"), ("new", "--dims")]


def test_no_command_line_accepts_an_abbreviated_flag(capsys):
    """argparse's default allow_abbrev would take `--stiff 400` for `--stiffness 400` and a
    README flag that is only a prefix would pass unnoticed: every parser refuses it (exit 2,
    "unrecognized arguments"), and the full flags parse."""
    from verify.__main__ import build_parser as verify_parser

    subs = _subparsers(_parser())
    assert subs["new"].parse_args(["--dim", "3", "--out", "p.safetensors", "--stiffness", "400"]).stiffness == [400.0]
    cases = [(subs["new"], ["--dim", "3", "--out", "p.safetensors", "--stiff", "400"]),
             (subs["train"], ["block2d", "--out", "r", "--iter", "3"]),
             (subs["eval"], ["r", "--start", "3"]),
             (verify_parser(), ["p.safetensors", "--bud", "quick"])]
    for parser, argv in cases:
        with pytest.raises(SystemExit) as exc:
            parser.parse_args(argv)
        assert exc.value.code == 2, argv
        assert "unrecognized arguments" in capsys.readouterr().err, argv
