"""The error of FDI sources: a recording or mapping that cannot be read."""
from __future__ import annotations

from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from joint_fdi.core.recording import Recording
    from joint_msgs_py.bag import BagError

__all__ = ['SourceError']


class SourceError(ValueError):
    """A recording or mapping cannot be read; the message names the file and the problem.

    ``partial`` is True when the source broke off after some messages (truncated or corrupt
    bag): ``messages_read`` of them were delivered, and
    :func:`joint_fdi.io.sources.load_recording` sets ``recording`` to the recording of those.
    """

    def __init__(self, message: str, partial: bool = False, messages_read: int = 0) -> None:
        super().__init__(message)
        self.partial = partial
        self.messages_read = messages_read
        self.recording: Recording | None = None

    @classmethod
    def from_bag_error(cls, err: BagError) -> SourceError:
        """The source error of a bag reader's :class:`joint_msgs_py.bag.BagError` (same text)."""
        return cls(str(err), partial=err.partial, messages_read=err.messages_read)
