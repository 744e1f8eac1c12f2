"""argparse pieces shared by every command line of the package (the commands and the paper's tools).

:class:`Accumulate`: a list option (``nargs="+"`` or ``"*"``) given more than once accumulates its
values (``--shape A --shape B`` = ``--shape A B``) instead of keeping only the last; the first use
replaces the default.
"""

from __future__ import annotations

import argparse


class Accumulate(argparse.Action):
    """``--x A B --x C`` -> [A, B, C]; the default is kept only while the option is not given."""

    def __call__(self, parser, namespace, values, option_string=None) -> None:
        current = getattr(namespace, self.dest, None)
        earlier = [] if current is None or current is self.default else list(current)
        setattr(namespace, self.dest, earlier + list(values))
