"""The documentation's code runs: README.md and every docs/*.md page.

The conventions (docs/tutorial.md, "Docs conventions", says the same to a reader):

* A fenced ```python block is **run**. The Python blocks of one page run in
  order, in one namespace, in a fresh temporary folder that is their working
  directory. The repository's folders that the docs name by relative path
  (``train/``, ``configs/``, ``examples/``, ``benchmarks/``, ``results/``,
  ``scripts/``, ``.venv``) are linked into it, so a block reads them as from the
  repository root, and whatever it writes (``runs/``, GIFs, JSON) stays in the
  temporary folder.
* A block that cannot run here is marked, on the line immediately before its
  fence, ``<!-- not run: REASON -->``; the reason is required (what it needs:
  a display, hours of training, a cluster, files only a long run writes).
* A ```bash, ```sh or ```console block is a command listing and is **not run**,
  unless the line before its fence is

  - ``<!-- run: quick -->``: every command in it runs as written, or
  - ``<!-- run: quick, with ARGS -->``: every command runs with ``ARGS``
    appended (a budget smaller than the one the page shows, e.g.
    ``budget=smoke``); the reader sees the marker, so the page says what ran.

  Commands run with the project's ``.venv/bin`` first on ``PATH`` (so
  ``python`` and ``dogsheep`` are the project's), in the page's temporary
  folder, between the page's Python blocks in document order: a Python block
  may read what a command before it wrote. In a console block the commands are
  the lines starting with ``$ ``. A trailing ``# comment`` is not part of the
  command; a line ending in ``\\`` continues on the next.
* A marker without a reason, an unknown marker (``<!-- run ... -->`` in any
  other form), a marker that is not immediately before a fence, and a ``with``
  on a Python block are errors.
* A block that takes more than seconds is made small (fewer episodes) or marked
  not run: this whole file must take well under 2 minutes on 2 cores.

The test fails on an unmarked Python block that raises, on a run-marked command
that exits non-zero, and on any malformed marker.
"""

from __future__ import annotations

import contextlib
import io
import os
import re
import subprocess
import sys
import time
import traceback
from dataclasses import dataclass, field
from pathlib import Path

os.environ.setdefault("MPLBACKEND", "Agg")

import pytest

REPO = Path(__file__).resolve().parents[1]
PAGES = [REPO / "README.md", *sorted((REPO / "docs").glob("*.md"))]
LINKED = (".venv", "train", "configs", "examples", "benchmarks", "results", "scripts")
COMMAND_LANGS = {"bash", "sh", "shell", "console"}
COMMAND_TIMEOUT = 120  # seconds for one run-marked command

FENCE = re.compile(r"^(\s*)(`{3,})\s*([\w+-]*)\s*$")
MARKER = re.compile(r"^\s*<!--\s*((?:not\s+)?run)\b(.*?)-->\s*$", re.IGNORECASE)
ANY_RUN_COMMENT = re.compile(r"<!--\s*(?:not\s+)?run\b", re.IGNORECASE)


class DocError(Exception):
    """A malformed marker or a block that failed: the message names the page and line."""


@dataclass
class Block:
    page: str
    line: int  # 1-based line of the opening fence
    lang: str
    code: str
    marker: str | None = None  # "not run", "run" or None
    reason: str = ""  # a not-run marker's reason
    extra: str = ""  # a run marker's appended arguments
    where: str = field(init=False)

    def __post_init__(self):
        self.where = f"{self.page}:{self.line}"

    @property
    def runs(self) -> bool:
        if self.lang == "python":
            return self.marker != "not run"
        return self.lang in COMMAND_LANGS and self.marker == "run"


def parse_marker(text: str, where: str) -> tuple[str, str, str]:
    """``(kind, reason, extra)`` of a marker line, or :class:`DocError`."""
    m = MARKER.match(text)
    if not m:
        raise DocError(f"{where}: a run marker must be a line of its own: <!-- not run: REASON --> or "
                       f"<!-- run: quick --> or <!-- run: quick, with ARGS -->; got {text.strip()!r}")
    kind = " ".join(m.group(1).lower().split())
    rest = m.group(2).strip()
    if kind == "not run":
        reason = rest[1:].strip() if rest.startswith(":") else ""
        if not re.search(r"[^\W\d_]{2,}", reason):
            raise DocError(f"{where}: a not-run marker needs its reason: <!-- not run: REASON -->, got {text.strip()!r}")
        return kind, reason, ""
    m2 = re.fullmatch(r":\s*quick\s*(?:,\s*with\s+(\S.*))?", rest)
    if not m2:
        raise DocError(f"{where}: unknown run marker {text.strip()!r}: use <!-- run: quick --> or "
                       "<!-- run: quick, with ARGS -->")
    return "run", "", (m2.group(1) or "").strip()


def parse_page(text: str, page: str) -> list[Block]:
    """The fenced blocks of a page, each with its marker; malformed or stray markers raise."""
    lines = text.splitlines()
    blocks, i, pending = [], 0, None  # pending: (line, kind, reason, extra) of a marker waiting for its fence
    while i < len(lines):
        line = lines[i]
        fence = FENCE.match(line)
        if fence:
            indent, ticks, lang = fence.group(1), fence.group(2), fence.group(3).lower()
            body, j = [], i + 1
            while j < len(lines) and not re.match(rf"^\s*{ticks}\s*$", lines[j]):
                body.append(lines[j][len(indent):] if lines[j].startswith(indent) else lines[j].lstrip())
                j += 1
            if j == len(lines):
                raise DocError(f"{page}:{i + 1}: a fence that is never closed")
            block = Block(page, i + 1, lang, "\n".join(body) + "\n")
            if pending is not None:
                block.marker, block.reason, block.extra = pending[1], pending[2], pending[3]
                if block.extra and lang == "python":
                    raise DocError(f"{block.where}: 'with ARGS' is for command blocks, not Python")
                if lang != "python" and lang not in COMMAND_LANGS:
                    raise DocError(f"{page}:{pending[0]}: a run marker before a {lang or 'plain'} block, "
                                   "which is never run")
                pending = None
            blocks.append(block)
            i = j + 1
            continue
        if pending is not None:
            raise DocError(f"{page}:{pending[0]}: a run marker must be on the line immediately before a fence")
        if ANY_RUN_COMMENT.match(line.strip()):  # a marker is a line of its own; one quoted in prose is not
            kind, reason, extra = parse_marker(line, f"{page}:{i + 1}")
            pending = (i + 1, kind, reason, extra)
        i += 1
    if pending is not None:
        raise DocError(f"{page}:{pending[0]}: a run marker with no block after it")
    return blocks


def strip_comment(line: str) -> str:
    """A shell line without its trailing ``# comment`` (a ``#`` outside quotes, after a blank)."""
    quote = None
    for k, ch in enumerate(line):
        if quote:
            if ch == quote:
                quote = None
        elif ch in "'\"":
            quote = ch
        elif ch == "#" and (k == 0 or line[k - 1].isspace()):
            return line[:k].rstrip()
    return line.rstrip()


def commands(block: Block) -> list[str]:
    """The commands of a command block, continuations joined, comments dropped."""
    out, current = [], ""
    for raw in block.code.splitlines():
        line = raw
        if block.lang == "console":
            if not current:
                if not line.lstrip().startswith("$ "):
                    continue  # output
                line = line.lstrip()[2:]
        line = strip_comment(line) if not line.rstrip().endswith("\\") else line.rstrip()
        if line.endswith("\\"):
            current += line[:-1] + " "
            continue
        current += line
        if current.strip():
            out.append(current.strip())
        current = ""
    if current.strip():
        out.append(current.strip())
    return out


def prepare_folder(folder: Path) -> None:
    """The page's working folder: the repository's folders the docs name, linked in."""
    for name in LINKED:
        if (REPO / name).exists() and not (folder / name).exists():
            (folder / name).symlink_to(REPO / name)


def command_env(folder: Path) -> dict:
    env = dict(os.environ)
    bin_dir = Path(sys.executable).parent
    env["PATH"] = f"{bin_dir}{os.pathsep}{env.get('PATH', '')}"
    env.update(MPLBACKEND="Agg", OMP_NUM_THREADS="1", MKL_NUM_THREADS="1",
               MPLCONFIGDIR=str(folder / ".mplconfig"), PYTHONDONTWRITEBYTECODE="1")
    return env


def run_blocks(blocks: list[Block], folder: Path) -> list[tuple[str, float, str]]:
    """Run a page's runnable blocks in order in ``folder``; :class:`DocError` on the first failure.
    Returns each run block's place, seconds and output."""
    prepare_folder(folder)
    namespace = {"__name__": "__docs__"}
    timings, here = [], os.getcwd()
    os.chdir(folder)
    try:
        for block in blocks:
            if not block.runs:
                continue
            start, output = time.perf_counter(), ""
            if block.lang == "python":
                out = io.StringIO()
                try:
                    with contextlib.redirect_stdout(out):
                        exec(compile(block.code, block.where, "exec"), namespace)
                except BaseException as err:  # SystemExit included: a block must not end the process
                    raise DocError(f"{block.where}: this Python block raised (mark it <!-- not run: REASON --> "
                                   f"if it cannot run here)\n{block.code}\n--- its output:\n{out.getvalue()[-3000:]}"
                                   f"\n--- traceback:\n{''.join(traceback.format_exception(err))[-4000:]}") from None
                output = out.getvalue()
            else:
                for cmd in commands(block):
                    full = f"{cmd} {block.extra}".strip()
                    try:
                        done = subprocess.run(["bash", "-c", full], cwd=folder, env=command_env(folder),
                                              capture_output=True, text=True, timeout=COMMAND_TIMEOUT)
                    except subprocess.TimeoutExpired:
                        raise DocError(f"{block.where}: {full!r} ran past {COMMAND_TIMEOUT} s: "
                                       "make it smaller or mark its block not run") from None
                    if done.returncode != 0:
                        raise DocError(f"{block.where}: {full!r} exited with {done.returncode}\n"
                                       f"{(done.stdout + done.stderr)[-4000:]}")
                    output += f"$ {full}\n{done.stdout}"
            timings.append((block.where, time.perf_counter() - start, output))
    finally:
        os.chdir(here)
    return timings


def rel(page: Path) -> str:
    return str(page.relative_to(REPO))


def page_blocks(page: Path) -> list[Block]:
    return parse_page(page.read_text(encoding="utf-8"), rel(page))


# -- the documentation ----------------------------------------------------------------------------
@pytest.fixture(autouse=True)
def one_thread():
    import torch

    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)


@pytest.mark.parametrize("page", PAGES, ids=rel)
def test_every_block_of_the_page_runs_or_says_why_not(page, tmp_path):
    blocks = page_blocks(page)  # a malformed marker fails here
    failure = None
    try:
        timings = run_blocks(blocks, tmp_path)
    except DocError as err:
        failure = str(err)
    if failure:
        pytest.fail(failure, pytrace=False)
    for where, seconds, output in timings:  # shown with pytest -s
        print(f"--- {where}: {seconds:.1f} s\n{output}", end="")


def test_every_marker_of_the_docs_is_well_formed_and_gives_its_reason():
    problems, markers = [], 0
    for page in PAGES:
        try:
            blocks = page_blocks(page)
        except DocError as err:
            problems.append(str(err))
            continue
        for b in blocks:
            markers += b.marker is not None
            if b.marker == "not run":
                assert len(b.reason.split()) >= 2, f"{b.where}: say what the block needs, not just {b.reason!r}"
    assert not problems, "\n".join(problems)
    assert markers > 0  # the docs do use them (the tutorial's commands are run-marked)


def test_the_tutorial_runs_every_block_but_the_window_and_follows_a_newcomers_order():
    blocks = page_blocks(REPO / "docs" / "tutorial.md")
    skipped = [b for b in blocks if b.lang in {"python", *COMMAND_LANGS} and not b.runs]
    assert [b.lang for b in skipped] == ["bash"] and "display" in skipped[0].reason, \
        [(b.where, b.reason) for b in skipped]
    assert "dogsheep play --speed-ratio 3" in skipped[0].code
    assert sum(b.runs and b.lang == "python" for b in blocks) >= 5
    assert sum(b.runs and b.lang in COMMAND_LANGS for b in blocks) >= 2
    headings = [line.lower() for line in (REPO / "docs" / "tutorial.md").read_text().splitlines()
                if line.startswith("## ")]
    steps = ["play", "baselines", "train", "learning curve", "your own policy", "self-play"]
    found = [next((k for k, h in enumerate(headings) if s in h), None) for s in steps]
    assert None not in found and found == sorted(found), (steps, headings)
    assert any("docs conventions" in h for h in headings)


def test_the_readme_links_the_tutorial_on_its_first_screen():
    first_screen = "\n".join((REPO / "README.md").read_text().splitlines()[:25])
    assert "(docs/tutorial.md)" in first_screen


# -- links between the pages ------------------------------------------------------------------------
LINK = re.compile(r"\[[^\]]*\]\(([^)\s]+)\)")


def slug(heading: str) -> str:
    """GitHub's anchor for a heading: lower case, punctuation dropped (letters, digits, _ and - kept,
    in any script), each space a hyphen."""
    text = re.sub(r"[`*]", "", heading.strip().lower())
    return re.sub(r"[^\w\- ]", "", text).replace(" ", "-")


def anchors(page: Path) -> set[str]:
    seen, out, fenced = {}, set(), False
    for line in page.read_text(encoding="utf-8").splitlines():
        if FENCE.match(line):
            fenced = not fenced
        m = re.match(r"^#{1,6}\s+(.*?)\s*#*\s*$", line)
        if m and not fenced:
            s = slug(m.group(1))
            n = seen.get(s, 0)
            out.add(s if n == 0 else f"{s}-{n}")
            seen[s] = n + 1
    return out


def broken_links(pages) -> list[str]:
    """Every relative link of ``pages`` (outside code) whose file or heading anchor does not exist."""
    broken = []
    for page in pages:
        text = re.sub(r"```.*?```", "", page.read_text(encoding="utf-8"), flags=re.S)
        for target in LINK.findall(text):
            if re.match(r"^[a-z]+:", target):  # http:, https:, mailto:
                continue
            path, _, anchor = target.partition("#")
            dest = (page.parent / path).resolve() if path else page
            if not dest.exists():
                broken.append(f"{page.name}: {target} (no such file)")
            elif anchor and dest.suffix == ".md" and anchor not in anchors(dest):
                broken.append(f"{page.name}: {target} (no heading with that anchor in {dest.name})")
    return broken


def test_every_relative_link_between_the_pages_resolves_with_its_anchor():
    broken = broken_links(PAGES)
    assert not broken, "\n".join(broken)


def test_the_link_check_finds_a_missing_page_and_a_missing_anchor(tmp_path):
    assert slug("Why DDPG stopped leaving at η ≥ 3 under γ = 0.95") == "why-ddpg-stopped-leaving-at-η--3-under-γ--095"
    assert slug("Self-play: `train/selfplay.py`") == "self-play-trainselfplaypy"
    (tmp_path / "b.md").write_text("# Title\n## Part\n## Part\n")
    (tmp_path / "a.md").write_text("[ok](b.md#part-1) [ok](b.md) [ok](#here)\n## Here\n"
                                   "[bad](b.md#nowhere) [bad](c.md) [web](https://x.org/c.md)\n")
    assert broken_links([tmp_path / "a.md"]) == ["a.md: b.md#nowhere (no heading with that anchor in b.md)",
                                                 "a.md: c.md (no such file)"]


# -- the runner itself: it must be able to fail ----------------------------------------------------
def page_of(tmp_path, text: str) -> list[Block]:
    return parse_page(text, "t.md")


def test_an_unmarked_python_block_that_raises_fails_and_a_marked_one_is_skipped(tmp_path):
    bad = "```python\nraise RuntimeError('drifted')\n```\n"
    with pytest.raises(DocError, match=r"t\.md:1: this Python block raised(.|\n)*drifted"):
        run_blocks(page_of(tmp_path, bad), tmp_path)
    marked = "<!-- not run: needs twenty minutes of training -->\n" + bad
    (b,) = page_of(tmp_path, marked)
    assert not b.runs and b.reason == "needs twenty minutes of training"
    assert run_blocks([b], tmp_path) == []


@pytest.mark.parametrize("marker", ["<!-- not run -->", "<!-- not run: -->", "<!-- not run:   42 -->",
                                    "<!-- run -->", "<!-- run: slow -->", "<!-- run: quick with x -->"])
def test_a_marker_without_its_reason_or_of_an_unknown_form_is_refused(tmp_path, marker):
    with pytest.raises(DocError):
        page_of(tmp_path, f"{marker}\n```bash\ntrue\n```\n")


def test_a_marker_away_from_a_fence_or_with_on_python_is_refused(tmp_path):
    with pytest.raises(DocError, match="immediately before"):
        page_of(tmp_path, "<!-- not run: needs a display -->\n\n```python\npass\n```\n")
    with pytest.raises(DocError, match="no block after it"):
        page_of(tmp_path, "text\n<!-- run: quick -->\n")
    with pytest.raises(DocError, match="not Python"):
        page_of(tmp_path, "<!-- run: quick, with budget=smoke -->\n```python\npass\n```\n")


def test_blocks_share_a_namespace_and_a_folder_in_order_and_commands_get_their_arguments(tmp_path):
    text = ("```python\nx = 41\n```\n"
            "<!-- run: quick, with --flag b=1 -->\n"
            "```bash\n"
            "python -c \"import sys, json; json.dump(sys.argv[1:], open('argv.json', 'w'))\" a \\\n"
            "    c   # a comment, not an argument\n"
            "```\n"
            "```bash\nfalse   # not run: unmarked\n```\n"
            "```python\nimport json, os\nassert x + 1 == 42\nassert json.load(open('argv.json')) == "
            "['a', 'c', '--flag', 'b=1']\nassert os.path.isdir('train')\n```\n")
    blocks = page_of(tmp_path, text)
    assert [b.runs for b in blocks] == [True, True, False, True]
    assert len(run_blocks(blocks, tmp_path)) == 3
    assert not (REPO / "argv.json").exists()


def test_a_run_marked_command_that_fails_fails(tmp_path):
    blocks = page_of(tmp_path, "<!-- run: quick -->\n```console\n$ echo fine\nfine\n$ exit 3\n```\n")
    assert commands(blocks[0]) == ["echo fine", "exit 3"]
    with pytest.raises(DocError, match="exited with 3"):
        run_blocks(blocks, tmp_path)
