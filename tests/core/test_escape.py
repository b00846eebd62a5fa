"""Escaping of free-text names for terminals, markdown, LaTeX and matplotlib (issue 22.15)."""

from __future__ import annotations

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from o2o_select.core import escape

HOSTILE = "a|b\x1b[31mred\x1b[0m\n\\input{/etc/passwd}$x$_%&#^~<>*`\u202e\x9b\x7f"


def test_terminal_shows_every_control_character_escaped():
    out = escape.terminal(HOSTILE)
    assert out.isprintable() and "\n" not in out
    assert "\\x1b[31mred\\x1b[0m\\x0a" in out
    assert "\\u202e\\x9b\\x7f" in out
    # names of every script, spaces and punctuation are left alone
    assert escape.terminal("Hopper-v4 médium 中文 a b") == "Hopper-v4 médium 中文 a b"
    assert escape.terminal(3) == "3"


def test_markdown_is_one_literal_cell():
    out = escape.markdown("x|y*z*_w_`c`[l](u)<b>")
    assert out == r"x\|y\*z\*\_w\_\`c\`\[l\]\(u\)\<b\>"
    assert "|" not in escape.markdown(HOSTILE).replace("\\|", "")
    assert escape.markdown("Hopper-v4 medium-replay") == "Hopper-v4 medium-replay"


def test_latex_prints_specials_and_runs_no_command():
    out = escape.latex(r"\input{/etc/passwd}")
    assert out == r"\textbackslash{}input\{/etc/passwd\}"
    assert escape.latex("a_b&c%d#e$f^g~h") == (
        r"a\_b\&c\%d\#e\$f\textasciicircum{}g\textasciitilde{}h"
    )
    assert escape.latex("x\ny") == r"x\textbackslash{}x0ay"


@settings(max_examples=200, deadline=None)
@given(st.text(max_size=40))
def test_latex_output_has_only_escaped_specials(text):
    out = escape.latex(text)
    # every backslash starts one of the commands put there; braces only close them
    stripped = out
    for cmd in (r"\textbackslash{}", r"\textasciicircum{}", r"\textasciitilde{}",
                r"\textless{}", r"\textgreater{}", r"\textbar{}"):  # fmt: skip
        stripped = stripped.replace(cmd, "")
    for ch in "{}$&#%_":
        stripped = stripped.replace("\\" + ch, "")
    assert not any(ch in stripped for ch in "\\{}$&#%_^~<>|"), (text, out)
    assert "\n" not in out and "\x1b" not in out


@settings(max_examples=200, deadline=None)
@given(st.text(max_size=40))
def test_markdown_escapes_every_pipe_and_hides_controls(text):
    out = escape.markdown(text)
    assert "\n" not in out and "\r" not in out and "\x1b" not in out
    # after removing escaped pairs no pipe or backquote is left
    k, bare = 0, []
    while k < len(out):
        if out[k] == "\\":
            k += 2
            continue
        bare.append(out[k])
        k += 1
    assert not set("|`*_<>[]") & set(bare), (text, out)


@pytest.mark.parametrize("text", ["plain", "a`b", "``x``", "`", "x`"])
def test_markdown_code_fences_around_any_backquotes(text):
    out = escape.markdown_code(text)
    fence = out[: len(out) - len(out.lstrip("`"))]
    inner = out[len(fence) : len(out) - len(fence)]
    assert out.endswith(fence) and fence not in inner
    assert inner.strip(" ") == text or inner == text


def test_plot_text_never_starts_mathtext():
    assert escape.plot_text("$\\input$") == "\\$\\input\\$"
    assert escape.plot_text("a\x1bb") == "a\\x1bb"
