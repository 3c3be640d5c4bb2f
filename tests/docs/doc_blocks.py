"""The commands shown in README.md and docs/: find every command block, read its ``docs-test``
marker, and run a page's blocks in order in a temporary folder (tests/docs/test_tutorials.py).

A command block is a fenced block whose language is ``sh``, ``bash``, ``console``, ``shell`` or
``python``. Each needs one marker, an HTML comment on the line(s) just before it (invisible on the
site; see docs/development.md, "Writing documentation"):

``<!-- docs-test: run -->``
    run in the page's session (one bash per page, one folder, blocks in page order); options:
    ``exit=N`` (expected exit code, default 0), ``timeout=S`` (default 600), and after ``;``
    ``image FILE=NAME`` (the block wrote FILE: a PNG, kept as docs/img/NAME when
    ``FLATUAV_WRITE_DOC_IMAGES=1``), ``screenshot HTML=NAME`` (headless Chromium's view of HTML),
    ``output`` (the next ``text`` block is what the block prints: checked, numbers masked).
``<!-- docs-test: same-as PAGE -->``
    each command line also runs in a ``run`` block of PAGE (docs-relative; README examples).
``<!-- docs-test: covered-by FILE -->``
    each command line appears in FILE (repository-relative), which runs it (a test, .ci/run).
``<!-- docs-test: parse-only REASON -->``
    not run here (REASON: a board on a serial port, a real vehicle): each ``flatuav`` line is
    parsed by the real CLI, each ``make`` line names a Makefile target.
"""

from __future__ import annotations

import dataclasses
import re
import shlex
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
DOCS = REPO / "docs"
COMMAND_LANGUAGES = ("sh", "bash", "console", "shell", "python")
KINDS = ("run", "same-as", "covered-by", "parse-only")
_MARKER = re.compile(r"^\s*<!--\s*docs-test:\s*(.*?)\s*-->\s*$")
_FENCE = re.compile(r"^(\s*)(```+|~~~+)\s*([\w+-]*)(.*)$")
_NUMBER = re.compile(r"[-+]?(?:\d+\.\d*|\.\d+|\d+)(?:[eE][-+]?\d+)?")


@dataclasses.dataclass
class Block:
    """One fenced block of a page."""

    page: Path
    line: int  # 1-based line of the opening fence
    language: str
    code: str
    marker: str | None  # the text after "docs-test:", or None

    @property
    def where(self) -> str:
        return f"{self.page.relative_to(REPO)}:{self.line}"

    @property
    def kind(self) -> str | None:
        return None if self.marker is None else self.marker.split(";")[0].split()[0]

    @property
    def args(self) -> str:
        head = (self.marker or "").split(";")[0].split(None, 1)
        return head[1] if len(head) > 1 else ""

    def options(self) -> dict[str, str]:
        """``key=value`` words of the marker's first directive (``exit=2``, ``timeout=300``)."""
        return dict(w.split("=", 1) for w in self.args.split() if "=" in w)

    def actions(self) -> list[tuple[str, str]]:
        """The ``;``-separated directives after the first: ``[("image", "a.png=b.png"), ...]``."""
        out = []
        for part in (self.marker or "").split(";")[1:]:
            words = part.strip().split(None, 1)
            if words:
                out.append((words[0], words[1] if len(words) > 1 else ""))
        return out

    def command_lines(self) -> list[str]:
        """The commands of a shell block, one per logical line (``\\`` continuations joined,
        comments and ``$ `` prompts removed, output lines of a console block dropped)."""
        if self.language == "python":
            return []
        lines, pending = [], ""
        console = self.language == "console"
        for raw in self.code.splitlines():
            text = raw.rstrip()
            if console:
                if not (text.startswith("$ ") or pending):
                    continue
                text = text[2:] if text.startswith("$ ") and not pending else text
            text = pending + text.strip()
            if text.endswith("\\"):
                pending = text[:-1] + " "
                continue
            pending = ""
            text = _strip_comment(text).strip()
            if text:
                lines.append(" ".join(text.split()))
        return lines


def _strip_comment(line: str) -> str:
    """``cmd  # note`` -> ``cmd`` (a ``#`` inside quotes stays)."""
    quote = None
    for i, ch in enumerate(line):
        if quote:
            quote = None if ch == quote else quote
        elif ch in "'\"":
            quote = ch
        elif ch == "#" and (i == 0 or line[i - 1].isspace()):
            return line[:i]
    return line


def doc_pages() -> list[Path]:
    """README.md and every page of the site's source (docs/notes/ is excluded from the build)."""
    pages = [REPO / "README.md"]
    pages += sorted(p for p in DOCS.rglob("*.md") if "notes" not in p.relative_to(DOCS).parts)
    return pages


def blocks(page: Path) -> list[Block]:
    """Every fenced block of ``page`` with the marker just before it (blank lines allowed)."""
    found: list[Block] = []
    lines = page.read_text(encoding="utf-8").splitlines()
    i, marker = 0, None
    while i < len(lines):
        m_marker = _MARKER.match(lines[i])
        if m_marker:
            marker = m_marker.group(1)
            i += 1
            continue
        m_fence = _FENCE.match(lines[i])
        if m_fence:
            indent, fence, language = m_fence.group(1), m_fence.group(2), m_fence.group(3).lower()
            start, body = i, []
            i += 1
            while i < len(lines) and not lines[i].strip().startswith(fence):
                body.append(lines[i][len(indent):] if lines[i].startswith(indent) else lines[i])
                i += 1
            found.append(Block(page, start + 1, language, "\n".join(body), marker))
            marker = None
        elif lines[i].strip():
            marker = None  # a marker belongs to the block right after it
        i += 1
    return found


def command_blocks(page: Path) -> list[Block]:
    return [b for b in blocks(page) if b.language in COMMAND_LANGUAGES]


def expected_output(page: Path, block: Block) -> Block | None:
    """The ``text`` block right after ``block`` (its ``output`` action)."""
    after = [b for b in blocks(page) if b.line > block.line]
    return after[0] if after and after[0].language == "text" else None


def normalise(line: str) -> str:
    """A printed line with its numbers masked and its spacing (and table padding) collapsed."""
    line = _NUMBER.sub("#", line)
    line = re.sub(r"[─━┄┈═]+", "-", line)
    return " ".join(line.split())


def output_matches(expected: str, actual: str) -> str | None:
    """None when every line of ``expected`` appears in ``actual`` in order, numbers masked; else
    the first line that does not. A ``...`` line skips anything; a line starting with ``...``
    matches a printed line that ends with the rest (a path that differs from machine to machine)."""
    have = [normalise(x) for x in actual.splitlines() if x.strip()]
    pos = 0
    for want_raw in expected.splitlines():
        want = normalise(want_raw)
        if not want or want == "...":
            continue
        tail = want[3:].lstrip("/") if want.startswith("...") else None
        while pos < len(have) and not (have[pos] == want if tail is None else have[pos].endswith(tail)):
            pos += 1
        if pos == len(have):
            return want_raw
        pos += 1
    return None


def flatuav_argv(line: str) -> list[str] | None:
    """The arguments of a ``flatuav ...`` command line (None for any other command)."""
    words = shlex.split(line.rstrip("&").strip())
    return words[1:] if words and words[0] == "flatuav" else None
