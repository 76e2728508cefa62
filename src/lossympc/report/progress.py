"""Progress lines for long runs (``lossympc reproduce``): each part as it starts, its steps
as they finish, and its end with the elapsed time; on a terminal also a bar over the parts.

Lines go to one stream (stderr by default), so that stdout keeps only the results
(``wrote DIR/report.html``)::

    reproduce: [1/3] ch2: chapter 2 (sets, Group A/B episodes, figures 2.3-2.6) ...
    reproduce:       ch2: designs of Group A and Group B done (0.9 s)
    reproduce: [1/3] ch2 done in 7.8 s
    ...
    reproduce: 3 parts done in 2 min 41 s
"""

from __future__ import annotations

import contextlib
import sys
import time
from collections.abc import Callable, Iterator, Sequence
from typing import IO, Any

__all__ = ["Progress", "format_seconds", "quiet"]


def quiet(line: str) -> None:
    """A ``log`` that says nothing (the default of the report parts)."""


def format_seconds(seconds: float) -> str:
    """``"7.8 s"`` below 90 s, else ``"2 min 41 s"``."""
    if seconds < 90:
        return f"{seconds:.1f} s"
    minutes, rest = divmod(int(round(seconds)), 60)
    return f"{minutes} min {rest} s"


class Progress:
    """Announce the parts of a run on ``stream`` (default: ``sys.stderr`` at call time).

    Parameters
    ----------
    parts : sequence of str
        The names of the parts, in the order they run (for ``[i/n]``).
    prefix : str
        Put before every line, e.g. ``"reproduce"``.
    stream : file-like, optional
        Where the lines go; default ``sys.stderr``.
    bar : bool, optional
        A tqdm bar over the parts; default: only when ``stream`` is a terminal.
    clock : callable
        Seconds as a float (``time.perf_counter``); tests pass a fake one.
    """

    def __init__(self, parts: Sequence[str], prefix: str = "reproduce",
                 stream: IO[str] | None = None, bar: bool | None = None,
                 clock: Callable[[], float] = time.perf_counter) -> None:
        self.parts = list(parts)
        self.prefix = prefix
        self.stream = stream if stream is not None else sys.stderr
        self.clock = clock
        self.t0 = clock()
        self._bar: Any = None
        if bar is None:
            bar = bool(getattr(self.stream, "isatty", lambda: False)())
        if bar and self.parts:
            from tqdm import tqdm

            self._bar = tqdm(total=len(self.parts), file=self.stream, unit="part",
                             leave=False, bar_format="{l_bar}{bar}| {n}/{total} parts "
                             "[{elapsed}]")  # fmt: skip

    def say(self, line: str) -> None:
        """One line on the stream (above the bar when there is one)."""
        text = f"{self.prefix}: {line}" if self.prefix else line
        if self._bar is not None:
            self._bar.write(text, file=self.stream)
        else:
            print(text, file=self.stream, flush=True)

    @contextlib.contextmanager
    def part(self, name: str, what: str = "") -> Iterator[Callable[[str], None]]:
        """Announce ``name`` now and its end (or failure) with the elapsed time.

        Yields a ``log(step)`` that prints ``name: step (seconds since the part began)``.
        An exception is announced as ``failed after ...`` and raised again.
        """
        i = self.parts.index(name) + 1 if name in self.parts else len(self.parts)
        tag = f"[{i}/{len(self.parts)}]"
        pad = " " * len(tag)
        start = self.clock()
        if self._bar is not None:
            self._bar.set_description_str(f"{self.prefix}: {name}")
        self.say(f"{tag} {name}" + (f": {what}" if what else "") + " ...")

        def log(step: str) -> None:
            self.say(f"{pad} {name}: {step} ({format_seconds(self.clock() - start)})")

        try:
            yield log
        except BaseException:
            self.say(f"{tag} {name} failed after {format_seconds(self.clock() - start)}")
            self.close()
            raise
        self.say(f"{tag} {name} done in {format_seconds(self.clock() - start)}")
        if self._bar is not None:
            self._bar.update(1)

    def close(self) -> float:
        """Remove the bar; return the seconds since the start."""
        if self._bar is not None:
            self._bar.close()
            self._bar = None
        return self.clock() - self.t0

    def finish(self) -> float:
        """Announce the total time of every part; return it in seconds."""
        total = self.close()
        n = len(self.parts)
        self.say(f"{n} part{'s' if n != 1 else ''} done in {format_seconds(total)}")
        return total
