"""Marked sections of a results file that one script owns: ``<!-- name:start -->`` ..
``<!-- name:end -->``. Host-side text handling; a script rewrites its own section and leaves
the rest of the file alone, and a report that rewrites a whole file keeps the others' sections."""
from __future__ import annotations

import re
from pathlib import Path

_SECTION = re.compile(r"<!-- (?P<name>[\w-]+):start -->\n.*?<!-- (?P=name):end -->\n?", re.S)


def sections(text: str) -> dict:
    """name -> the whole marked block (markers included) found in ``text``."""
    return {m.group("name"): m.group(0) for m in _SECTION.finditer(text)}


def block(name: str, body: str) -> str:
    return f"<!-- {name}:start -->\n{body.rstrip()}\n<!-- {name}:end -->\n"


def set_section(path, name: str, body: str) -> None:
    """Replace section ``name`` of the file at ``path`` by ``body`` (appended when absent)."""
    path = Path(path)
    text = path.read_text() if path.is_file() else ""
    new = block(name, body)
    if name in sections(text):
        text = _SECTION.sub(lambda m: new if m.group("name") == name else m.group(0), text)
    else:
        text = text.rstrip() + ("\n\n" if text.strip() else "") + new
    path.write_text(text)


def keep_sections(path, text: str) -> str:
    """``text`` (a whole new file) with the marked sections of the file at ``path`` that it
    lacks appended, so that rewriting the file does not drop another script's section."""
    path = Path(path)
    existing = sections(path.read_text()) if path.is_file() else {}
    mine = sections(text)
    extra = [b for n, b in existing.items() if n not in mine]
    return text.rstrip() + "\n\n" + "\n".join(e.rstrip() + "\n" for e in extra) if extra else text
