"""Text from files on its way to a terminal or a picture: never raw control characters, always encodable.

Scenario names and descriptions come from files a user may not have written. Printed raw, an ANSI
escape in a name recolours or clears the terminal, and a lone surrogate (valid in a Python str, not
in UTF-8) makes ``print`` and matplotlib raise. :func:`printable` is the one helper every printer
uses; the loader also refuses such names (docs/scenarios.md), so this guards the other sources
(a world message, a robot name, a reason from a peer).
"""

from __future__ import annotations

__all__ = ["printable"]


def printable(text: object) -> str:
    """``text`` as a str safe to print: control and format characters, escapes and lone
    surrogates become ``\\xNN`` or ``\\uNNNN`` (tab and newline too: a name stays on one line);
    everything else (any script, emoji) is kept.

    >>> printable("box\\x1b[31m red")
    'box\\\\x1b[31m red'
    >>> printable("caf\\u00e9 \\ud800")
    'café \\\\ud800'
    >>> printable("tab\\tnew\\nline")
    'tab\\\\x09new\\\\x0aline'
    """
    s = str(text)
    if s.isprintable():  # the common case: no copy
        return s
    return "".join(ch if ch.isprintable() else _escape(ch) for ch in s)


def _escape(ch: str) -> str:
    code = ord(ch)
    if code < 0x100:
        return f"\\x{code:02x}"
    return f"\\u{code:04x}" if code < 0x10000 else f"\\U{code:08x}"
