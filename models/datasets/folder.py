"""Dataset folders written whole or not at all: a temporary sibling, renamed into place."""

from __future__ import annotations

import contextlib
import logging
import shutil
import uuid
from collections.abc import Callable, Iterator
from pathlib import Path

from topomap.errors import TopomapError

logger = logging.getLogger(__name__)

PARTIAL_SUFFIX = ".partial"
"""Ends the name of the temporary sibling an export writes into (``.NAME.XXXX.partial``)."""


@contextlib.contextmanager
def write_folder_atomically(
    out: Path, error: Callable[[str], TopomapError] = TopomapError
) -> Iterator[Path]:
    """A temporary sibling of ``out`` to write into, renamed to ``out`` when the block ends.

    The sibling lies in ``out``'s parent (created if missing), so the rename stays on one file
    system and readers see either no folder or the whole one. When the block raises, the
    sibling is removed and ``out`` stays as it was (absent, or the empty folder it was).

    Args:
        out: The folder to create; absent or empty (an empty folder is replaced).
        error: Builds the error raised when ``out`` cannot take the new folder.

    Yields:
        The temporary folder to write into.

    Raises:
        TopomapError: (made by ``error``) ``out`` holds files by the time the block ends, for
            example another export's; it is kept untouched and the new folder is removed.
    """
    out.parent.mkdir(parents=True, exist_ok=True)
    partial = out.parent / f".{out.name}.{uuid.uuid4().hex[:12]}{PARTIAL_SUFFIX}"
    partial.mkdir()  # like any folder (umask), unlike mkdtemp's 0700
    try:
        yield partial
        try:
            partial.rename(out)
        except OSError as err:
            raise error(
                f"{out}: cannot put the new folder in place ({err.strerror}); "
                "it was left as it is and nothing was written"
            ) from err
    except BaseException:
        shutil.rmtree(partial)
        raise
    logger.debug("renamed %s to %s", partial, out)
