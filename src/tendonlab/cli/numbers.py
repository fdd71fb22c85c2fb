"""The one check of every numeric command-line option: :class:`Number`, and the common kinds.

Every option of every command that takes a number parses it with a :class:`Number`, so NaN,
infinities and values out of the option's range are a usage error naming the option and its
range, never a value that switches a later check off (``test_cli_conventions.py`` walks every
parser to hold this).
"""

from __future__ import annotations

import argparse

__all__ = ["COUNT", "FRACTION", "NONNEGATIVE", "NONNEGATIVE_COUNT", "PORT", "POSITIVE", "PROBABILITY", "SEED", "Number"]


class Number:
    """An argparse type: a finite number (an integer for ``kind=int``) from ``low`` to ``high``
    (either None: unbounded; ``above``: strictly greater than it). The one check of every
    numeric option: NaN, infinities and values out of range are refused with the option's
    range, never passed on to switch a check off.

    Examples
    --------
    >>> Number(float, above=0)("0.5"), Number(int, low=1)("3")
    (0.5, 3)
    >>> Number(float, above=0)("nan")
    Traceback (most recent call last):
    ...
    argparse.ArgumentTypeError: 'nan' is not a finite number (> 0)
    >>> Number(int, low=1)("-5")
    Traceback (most recent call last):
    ...
    argparse.ArgumentTypeError: -5 is out of range: must be an integer >= 1
    """

    def __init__(self, kind: type = float, *, low: float | None = None, high: float | None = None,
                 above: float | None = None) -> None:
        self.kind, self.low, self.high, self.above = kind, low, high, above
        self.__name__ = "integer" if kind is int else "number"  # argparse names the type in its own errors

    def describe(self) -> str:
        """The range in words: ``> 0``, ``from 0 to 0.5``, ``>= 1``."""
        parts = []
        if self.above is not None:
            parts.append(f"> {self.above:g}")
        if self.low is not None and self.high is not None:
            parts.append(f"from {self.low:g} to {self.high:g}")
        elif self.low is not None:
            parts.append(f">= {self.low:g}")
        elif self.high is not None:
            parts.append(f"<= {self.high:g}")
        return " and ".join(parts) or "any value"

    def __call__(self, text: str):
        what = "an integer" if self.kind is int else "a finite number"
        try:
            value = float(text)
        except (TypeError, ValueError):
            raise argparse.ArgumentTypeError(f"{text!r} is not {what} ({self.describe()})") from None
        if value != value or value in (float("inf"), float("-inf")):
            raise argparse.ArgumentTypeError(f"{text!r} is not a finite number ({self.describe()})")
        if self.kind is int:
            if value != int(value) or not text.strip().lstrip("+-").isdigit():
                raise argparse.ArgumentTypeError(f"{text!r} is not an integer ({self.describe()})")
            value = int(text)
        bad = ((self.above is not None and not value > self.above) or (self.low is not None and value < self.low)
               or (self.high is not None and value > self.high))
        if bad:
            raise argparse.ArgumentTypeError(f"{text} is out of range: must be {what.replace('a finite number', 'a number')} "
                                             f"{self.describe()}")
        return value


#: The numeric options' common kinds.
SEED = Number(int, low=0)
COUNT = Number(int, low=1)
NONNEGATIVE_COUNT = Number(int, low=0)
POSITIVE = Number(float, above=0)
NONNEGATIVE = Number(float, low=0)
FRACTION = Number(float, low=0, high=0.99)  # a held-out or validation share: something is left to train on
PROBABILITY = Number(float, low=0, high=1)
PORT = Number(int, low=0, high=65535)
