"""A rich progress bar of bytes and messages (off when not a terminal or when asked)."""

from __future__ import annotations

from types import TracebackType

from rich.console import Console
from rich.progress import (
    BarColumn,
    DownloadColumn,
    Progress,
    TaskID,
    TextColumn,
    TimeElapsedColumn,
    TransferSpeedColumn,
)

__all__ = ["IngestProgress"]


class IngestProgress:
    """Context manager; ``update(bytes_done, n_messages)`` is cheap to call often."""

    def __init__(self, label: str, total_bytes: int, enabled: bool) -> None:
        console = Console(stderr=True)
        self.enabled = enabled and console.is_terminal
        self._p: Progress | None = None
        self._task: TaskID | None = None
        if self.enabled:
            self._p = Progress(
                TextColumn("[bold]{task.description}"),
                BarColumn(),
                DownloadColumn(),
                TransferSpeedColumn(),
                TextColumn("{task.fields[msgs]:>10,} msgs"),
                TimeElapsedColumn(),
                console=console,
                transient=False,
            )
            self._task = self._p.add_task(label, total=max(total_bytes, 1), msgs=0)

    def update(self, bytes_done: int, n_messages: int) -> None:
        if self._p is not None and self._task is not None:
            self._p.update(self._task, completed=bytes_done, msgs=n_messages)

    def __enter__(self) -> IngestProgress:
        if self._p is not None:
            self._p.start()
        return self

    def __exit__(
        self, et: type[BaseException] | None, e: BaseException | None, tb: TracebackType | None
    ) -> None:
        if self._p is not None:
            self._p.stop()
