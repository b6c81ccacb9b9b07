"""The paper's analyses of finished runs (issue 8).

    python analysis/buffer_distribution.py RUN_SPP RUN_VANILLA   # Appendix E.2, Figure 8
    python analysis/paths.py RUN                                  # Figure 5c/5d, planned vs actual (x, y)

Both report bad input as one `error:` line on stderr and exit 2, never with a traceback.
"""

from __future__ import annotations

import contextlib
import inspect
import io
import re
import sys
from typing import NoReturn, TypeVar

import tyro

T = TypeVar("T")


def fail(message: str, code: int = 2) -> NoReturn:
    print(f"error: {message}", file=sys.stderr)
    sys.exit(code)


# tyro 1.0.17 joins a docstring's lines before it dedents them and keeps a break before any line not starting with a
# letter, so our wrapped field docstrings broke mid-sentence in --help: dedent, then join every line but a blank one,
# an indented one and a "- " item (harness.py does the same for the training scripts, which import only it)
tyro._strings.remove_single_line_breaks = lambda text: re.sub(r"(?<=\S)\n(?!\s|- )", " ", inspect.cleandoc(text))


def parse_cli(args_type: type[T], argv: list[str], description: str) -> T:
    """tyro's parse; a usage error, which tyro draws as a box, comes out as one `error:` line."""
    captured = io.StringIO()
    try:
        with contextlib.redirect_stderr(captured):
            return tyro.cli(args_type, args=argv, description=description)
    except SystemExit as exit_:
        if not exit_.code:  # --help
            raise
        message = []
        for line in captured.getvalue().splitlines()[1:]:  # the box's title line, then the message, then a rule
            text = line.strip().strip("\u2502").strip()
            if not text or set(text) <= set("\u2500\u2570\u256f"):
                break
            message.append(text)
        fail(f"{' '.join(message) or 'cannot parse the command line'} (see --help)")
