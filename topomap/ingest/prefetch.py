"""Node images kept and decoded during the first pass, so most recordings are read only once.

An :class:`~topomap.ingest.sync.OnlineNodeSelector` predicts, as the messages stream by, which
fixes become nodes and which image of each camera goes with them. Those images are
deserialised at once and handed to a thread pool that validates them (a full decode; OpenCV
releases the GIL, so both cores decode while the main thread reads) and gives them their
stored form. The batch plan made after the pass is the truth: images it needs that were not
predicted are read in a second pass, predicted ones it does not need are dropped.
"""

from __future__ import annotations

import logging
from collections import deque
from collections.abc import Sequence
from concurrent.futures import Future, ThreadPoolExecutor

from topomap.geometry.geodesy import GeoOrigin
from topomap.ingest import messages as m
from topomap.ingest.images import StoredImage, store_image_message
from topomap.ingest.recording import RawMessage, Recording
from topomap.ingest.sync import OnlineNodeSelector, TangentPlane, is_fix_usable

logger = logging.getLogger(__name__)

LOOKAHEAD_S = 1.0
"""How far (log time) past a fix the selector waits for its images, beyond the tolerance."""


class ImagePrefetch:
    """Keeps and decodes the predicted node images of one pass over a recording."""

    def __init__(
        self,
        recording: Recording,
        cameras: Sequence[str],
        *,
        spacing_m: float,
        tolerance_s: float,
        max_gps_std_m: float,
        origin: GeoOrigin | None,
        pool: ThreadPoolExecutor,
        is_full_decode: bool = False,
    ) -> None:
        """Start predicting.

        Args:
            recording: The recording being read (for deserialising kept images).
            cameras: Camera names, in the robot config's order.
            spacing_m: d.
            tolerance_s: Largest gap between a node and its images.
            max_gps_std_m: Fixes less precise than this are not nodes (as in the batch plan).
            origin: The map's origin, or None to take the first usable fix.
            pool: Threads that decode.
            is_full_decode: Validate JPEGs by a full decode (see :func:`store_image_message`).
        """
        self.recording = recording
        self.pool = pool
        self.is_full_decode = is_full_decode
        self.max_gps_std_m = max_gps_std_m
        self._plane = TangentPlane(origin.lat_deg, origin.lon_deg) if origin is not None else None
        tolerance_ns = round(tolerance_s * 1e9)
        lookahead_ns = tolerance_ns + round(LOOKAHEAD_S * 1e9)
        self._selector = OnlineNodeSelector(cameras, spacing_m, tolerance_ns, lookahead_ns)
        self._horizon_ns = 3 * lookahead_ns
        self._recent: dict[str, deque[tuple[int, int, RawMessage]]] = {c: deque() for c in cameras}
        """Per camera: (ordinal, log_ns, raw) of the images of the last few seconds."""
        self.futures: dict[tuple[str, int], tuple[Future[StoredImage], object]] = {}
        """(camera, ordinal) -> (decode future, deserialised message) of predicted images."""

    def add_image(self, camera: str, ordinal: int, stamp_ns: int, raw: RawMessage) -> None:
        """An image message of ``camera`` with header stamp ``stamp_ns``."""
        self._selector.add_image(camera, ordinal, stamp_ns, raw.log_time_ns)
        recent = self._recent[camera]
        recent.append((ordinal, raw.log_time_ns, raw))
        while recent and recent[0][1] < raw.log_time_ns - self._horizon_ns:
            recent.popleft()

    def add_fix(self, fix: m.GpsFix, stamp_ns: int, log_ns: int) -> None:
        """A GPS fix (with its stamp on the clock the plan uses)."""
        if not is_fix_usable(
            fix.status, fix.lat_deg, fix.lon_deg, fix.alt_m, fix.variance_m2, self.max_gps_std_m
        ):
            return
        if self._plane is None:
            self._plane = TangentPlane(fix.lat_deg, fix.lon_deg)
        east, north = self._plane.to_east_north(fix.lat_deg, fix.lon_deg)
        self._selector.add_fix(stamp_ns, east, north, log_ns)

    def advance(self, log_ns: int) -> None:
        """The log reached ``log_ns``: keep and decode the images of newly decided nodes."""
        picks = self._selector.advance(log_ns)
        if picks:
            self._keep(picks)

    def finish(self) -> None:
        """The pass ended: decide the remaining fixes."""
        self._keep(self._selector.finish())

    def submit(self, msgtype: str, message: object) -> Future[StoredImage]:
        """Decode and convert one deserialised image message on the pool."""
        return self.pool.submit(
            store_image_message, msgtype, message, is_full_decode=self.is_full_decode
        )

    def _keep(self, picks: list[tuple[str, int]]) -> None:
        for camera, ordinal in picks:
            raw = next((r for o, _, r in self._recent[camera] if o == ordinal), None)
            if raw is None or (camera, ordinal) in self.futures:
                continue
            message = self.recording.deserialize(raw)
            future = self.submit(raw.msgtype, message)
            self.futures[(camera, ordinal)] = (future, message)
