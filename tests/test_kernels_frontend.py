"""The engine's patch of Taichi's front end (tmem.engine.kernels._memoise_source_wrapping):
the memoised wrapping gives the strings that Taichi's own would."""

import inspect
import textwrap

from taichi.lang.ast import ast_transformer_utils as au

from tmem.engine import kernels


def test_memoised_wrapping_gives_textwraps_lines():
    assert getattr(au.TextWrapper, "memoised", False)
    source = inspect.getsource(kernels).splitlines()
    # source lines and the position notes' markers under them, as get_pos_info builds them
    texts = source + [" " * 8 + "^" * 30 + " " * 60, "x" * 200, "", "   "]
    for width in (80, 20):
        for _ in range(2):  # the first call fills the memo, the second reads it
            for text in texts:
                got = au.TextWrapper(width=width).wrap(text)
                assert got == textwrap.TextWrapper(width=width).wrap(text), text
                got.append("changed")  # a caller's list is its own
                assert au.TextWrapper(width=width).wrap(text) != got
    assert au.TextWrapper(width=80, max_lines=1).wrap("a " * 100) == \
        textwrap.TextWrapper(width=80, max_lines=1).wrap("a " * 100)
