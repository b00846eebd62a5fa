"""Escaping of user-supplied names for the places the program prints them.

Bank env / dataset / candidate names, strategy names of replay records and file
paths are free text.  Each output format gets one pure function:

- :func:`terminal`: control and format characters (ANSI escapes, newlines,
  bidirectional overrides, ...) shown as ``\\xNN`` / ``\\uNNNN``, so a name can
  neither drive the terminal nor break a one-line message;
- :func:`markdown`: :func:`terminal`, then every character markdown gives a
  meaning (``|``, ``*``, ``_``, backquotes, brackets, ``<``, ...) backslash-escaped,
  so a name is one literal table cell;
- :func:`latex`: :func:`terminal`, then LaTeX's special characters replaced by
  commands that print them, so ``\\input{/etc/passwd}`` is printed, not run;
- :func:`markdown_code`: text as one markdown code span, whatever backquotes it holds;
- :func:`plot_text`: :func:`terminal` with ``$`` escaped, so matplotlib never
  reads a name as mathtext.
"""

from __future__ import annotations

import unicodedata

#: Unicode categories shown escaped: controls (C0, DEL, C1), format characters
#: (bidirectional overrides, zero-width joiners, ...), surrogates, private use,
#: unassigned code points, and line and paragraph separators.
_HIDDEN = frozenset({"Cc", "Cf", "Cs", "Co", "Cn", "Zl", "Zp"})

#: Characters with a meaning in CommonMark / GitHub markdown (tables included);
#: a backslash before any ASCII punctuation is always a literal.
_MARKDOWN = frozenset("\\`*_{}[]<>()#+!|~$&")

#: LaTeX's special characters and text-mode commands that print them.
_LATEX = {
    "\\": r"\textbackslash{}",
    "{": r"\{",
    "}": r"\}",
    "$": r"\$",
    "&": r"\&",
    "#": r"\#",
    "%": r"\%",
    "_": r"\_",
    "^": r"\textasciicircum{}",
    "~": r"\textasciitilde{}",
    "<": r"\textless{}",
    ">": r"\textgreater{}",
    "|": r"\textbar{}",
}


def _visible(ch: str) -> str:
    code = ord(ch)
    if code < 0x100:
        return f"\\x{code:02x}"
    if code < 0x10000:
        return f"\\u{code:04x}"
    return f"\\U{code:08x}"


def terminal(text: object) -> str:
    """``str(text)`` with every control or format character shown as an escape.

    Parameters
    ----------
    text
        A name, a path or a message (anything; ``str`` is applied first).

    Returns
    -------
    str
        One printable line: ``"a\\x1b[31mb"`` for ``"a" + ESC + "[31mb"``;
        other characters (letters of every script, spaces, punctuation) unchanged.
    """
    s = str(text)
    if s.isprintable():
        return s
    return "".join(_visible(ch) if unicodedata.category(ch) in _HIDDEN else ch for ch in s)


def markdown(text: object) -> str:
    """``text`` as a literal markdown table cell or inline text.

    Parameters
    ----------
    text
        A name (``str`` is applied first).

    Returns
    -------
    str
        :func:`terminal`'s result with markdown's special characters
        backslash-escaped: ``"a|b"`` -> ``"a\\|b"``, ``"*x*"`` -> ``"\\*x\\*"``.
    """
    return "".join("\\" + ch if ch in _MARKDOWN else ch for ch in terminal(text))


def latex(text: object) -> str:
    """``text`` as literal LaTeX text (inside ``\\textsc{...}``, a table cell, ...).

    Parameters
    ----------
    text
        A name (``str`` is applied first).

    Returns
    -------
    str
        :func:`terminal`'s result with ``\\ { } $ & # % _ ^ ~ < > |`` replaced by
        the commands that print them: ``"\\input{x}"`` ->
        ``"\\textbackslash{}input\\{x\\}"``.
    """
    return "".join(_LATEX.get(ch, ch) for ch in terminal(text))


def markdown_code(text: object) -> str:
    """``text`` as one markdown code span (a command line, a path).

    Parameters
    ----------
    text
        Anything (``str`` is applied first).

    Returns
    -------
    str
        :func:`terminal`'s result between fences of one backquote more than its
        longest run of backquotes (CommonMark's rule), padded with a space where
        it starts or ends with a backquote.
    """
    s = terminal(text)
    run = longest = 0
    for ch in s:
        run = run + 1 if ch == "`" else 0
        longest = max(longest, run)
    fence = "`" * (longest + 1)
    pad = " " if s.startswith("`") or s.endswith("`") else ""
    return f"{fence}{pad}{s}{pad}{fence}"


def plot_text(text: object) -> str:
    """``text`` for a matplotlib label or title: :func:`terminal`, every ``$`` escaped.

    Returns
    -------
    str
        Plain text for matplotlib (an escaped ``\\$`` prints as ``$``; with no
        unescaped pair of ``$`` nothing is parsed as mathtext).
    """
    return terminal(text).replace("$", r"\$")
