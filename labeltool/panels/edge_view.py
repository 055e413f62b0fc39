"""The docked panel with both nodes' panoramas, the label buttons and the status line."""

from __future__ import annotations

import logging
import threading
from collections import OrderedDict
from collections.abc import Callable
from dataclasses import dataclass
from typing import Literal

import numpy as np
import viser

from labeltool.evidence import EdgeEvidence
from labeltool.render import (
    NODE_A_RGB,
    NODE_B_RGB,
    ImageArray,
    compose_panorama,
    decode_image,
    placeholder_image,
    relative_position,
)
from labeltool.session import MapContext
from topomap.geometry.frames import transform_from_pose
from topomap.model import NodeKind, Traversability
from topomap.store.store import Store

logger = logging.getLogger(__name__)

PANEL_WIDTH_PX = 1000
"""Width of the docked panel: each panorama is drawn at least 900 px wide on a 1920 screen."""
CAMERA_WIDTH_PX = 320
"""Width each camera image is decoded (and scaled) to: three make a 960 px panorama."""

LABEL_BUTTONS: dict[str, Traversability | None] = {
    "Traversable": Traversability.TRAVERSABLE,
    "Untraversable": Traversability.UNTRAVERSABLE,
    "Can't tell": Traversability.UNKNOWN,
}
"""Visible button names (the UI's contract with users and browser tests) -> label state."""
Hotkey = Literal["T", "R", "C", "S", "Z"]

HOTKEYS: dict[str, Hotkey] = {
    "Traversable": "T",
    "Untraversable": "R",
    "Can't tell": "C",
    "Skip": "S",
    "Undo": "Z",
}
"""Button name -> hotkey (T and R as in the reference release's labeler)."""


@dataclass(frozen=True, slots=True)
class EdgeImages:
    """What the panel shows for one edge."""

    edge: int
    panorama_a: ImageArray
    """(H, W, 3) node A's cameras with B projected in."""
    panorama_b: ImageArray
    """(H, W, 3) node B's cameras with A projected in."""
    a_sees_b: list[bool]
    """Per camera of A, whether B is visible in it."""
    b_sees_a: list[bool]
    title: str


class DecodedImages:
    """A bounded, thread-safe cache of nodes' decoded camera images (LRU by node).

    Neighbouring edges share nodes, so most labels reuse an end's images; the app also warms
    it for the edges that come next.
    """

    def __init__(self, max_nodes: int = 64) -> None:
        self.max_nodes = max_nodes
        self._lock = threading.Lock()
        self._images: OrderedDict[tuple[int, int], list[ImageArray] | None] = OrderedDict()

    def get(self, store: Store, context: MapContext, node: int) -> list[ImageArray] | None:
        """The node's images in camera order at :data:`CAMERA_WIDTH_PX`, or None if missing."""
        key = (context.info.id, node)
        with self._lock:
            if key in self._images:
                self._images.move_to_end(key)
                return self._images[key]
        records = store.node_images(context.info.id, node)
        by_camera = {r.camera: r for r in records}
        cameras = context.info.cameras
        images = (
            [decode_image(by_camera[c.name].data, CAMERA_WIDTH_PX) for c in cameras]
            if cameras and all(c.name in by_camera for c in cameras)
            else None
        )
        with self._lock:
            self._images[key] = images
            while len(self._images) > self.max_nodes:
                self._images.popitem(last=False)
        return images

    def warm(self, store: Store, context: MapContext, edges: tuple[int, ...]) -> None:
        """Decode the visited ends of ``edges`` ahead of time."""
        for edge in edges:
            for node in context.topo.edges[edge]:
                if context.topo.node_kinds[node] == NodeKind.VISITED.code:
                    self.get(store, context, int(node))


def _node_panorama(
    store: Store,
    context: MapContext,
    viewer: int,
    target: int,
    target_rgb: tuple[int, int, int],
    viewer_rgb: tuple[int, int, int],
    cache: DecodedImages,
) -> tuple[ImageArray, list[bool]]:
    topo = context.topo
    cameras = list(context.info.cameras)
    width = CAMERA_WIDTH_PX * max(1, len(cameras))
    if topo.node_kinds[viewer] == NodeKind.FRONTIER.code:
        return placeholder_image(width, CAMERA_WIDTH_PX // 3, f"node {viewer}: frontier"), []
    images = cache.get(store, context, viewer)
    if images is None:
        return placeholder_image(width, CAMERA_WIDTH_PX // 3, f"node {viewer}: no images"), []
    position_viewer = topo.positions[viewer]
    orientation_viewer = topo.orientations[viewer]
    relative = relative_position(position_viewer, orientation_viewer, topo.positions[target])
    T_world_viewer = transform_from_pose(position_viewer, orientation_viewer)
    return compose_panorama(
        images,
        cameras,
        T_world_viewer,
        topo.positions[target],
        target_rgb,
        f"{target}: {relative.describe()}",
        border_rgb=viewer_rgb,
    )


def render_edge(
    store: Store, context: MapContext, edge: int, cache: DecodedImages | None = None
) -> EdgeImages:
    """Load and compose both panoramas of ``edge`` (decoding through ``cache`` if given)."""
    topo = context.topo
    cache = cache if cache is not None else DecodedImages(max_nodes=2)
    a, b = (int(x) for x in topo.edges[edge])
    panorama_a, a_sees_b = _node_panorama(store, context, a, b, NODE_B_RGB, NODE_A_RGB, cache)
    panorama_b, b_sees_a = _node_panorama(store, context, b, a, NODE_A_RGB, NODE_B_RGB, cache)
    distance_m = float(np.linalg.norm(topo.positions[a] - topo.positions[b]))
    item = topo.edge(edge)
    title = (
        f"**Edge {edge}**: node {a} (blue) – node {b} (yellow), {distance_m:.1f} m, "
        f"{item.kind.value}, visibility {item.visibility.value}"
    )
    return EdgeImages(edge, panorama_a, panorama_b, a_sees_b, b_sees_a, title)


@dataclass(frozen=True, slots=True)
class EdgePanel:
    """Handles of the edge panel of one client."""

    panel: viser.PanelHandle
    title: viser.GuiMarkdownHandle
    image_a: viser.GuiImageHandle
    image_b: viser.GuiImageHandle
    comment: viser.GuiTextHandle
    buttons: dict[str, viser.GuiButtonHandle]
    commands: dict[str, viser.CommandHandle]
    status: viser.GuiMarkdownHandle
    message: viser.GuiMarkdownHandle
    verdict: viser.GuiMarkdownHandle
    """The model's edge probability (or how to choose a model)."""
    labels: viser.GuiMarkdownHandle
    """Each annotator's label, and in review why the edge is in the queue."""
    model_a: viser.GuiMarkdownHandle
    """The model on each of node A's images, under A's panorama."""
    model_b: viser.GuiMarkdownHandle

    def show(
        self,
        images: EdgeImages | None,
        status_line: str,
        message: str = "",
        evidence: EdgeEvidence | None = None,
    ) -> None:
        """Show an edge (or "queue empty") with what was said about it and the status line."""
        if images is None:
            empty = placeholder_image(PANEL_WIDTH_PX, 240, "no edge left in this queue")
            self.title.content = "**No edge left in this queue.**"
            self.image_a.image = empty
            self.image_b.image = empty
        else:
            self.title.content = images.title
            self.image_a.image = images.panorama_a
            self.image_b.image = images.panorama_b
        shown = evidence if images is not None else None
        self.verdict.content = shown.model_markdown() if shown else ""
        self.labels.content = shown.labels_markdown() if shown else ""
        self.model_a.content = shown.images_markdown("A") if shown else ""
        self.model_b.content = shown.images_markdown("B") if shown else ""
        self.comment.value = ""  # type: ignore[misc]  # viser: setter takes T | ndarray
        self.status.content = status_line
        self.message.content = message


def build_edge_panel(client: viser.ClientHandle) -> EdgePanel:
    """Dock the labeling panel for one client (call only once it is authorised)."""
    gui = client.gui
    panel = gui.add_panel()
    blank = placeholder_image(PANEL_WIDTH_PX, 240, "loading…")
    with panel.add_tab("Edge"):
        title = gui.add_markdown("**Loading…**")
        verdict = gui.add_markdown("")
        labels = gui.add_markdown("")
        image_a = gui.add_image(blank, label="Node A (blue)", format="jpeg", jpeg_quality=85)
        model_a = gui.add_markdown("")
        image_b = gui.add_image(blank, label="Node B (yellow)", format="jpeg", jpeg_quality=85)
        model_b = gui.add_markdown("")
        buttons = {
            "Traversable": gui.add_button("Traversable", color="green"),
            "Untraversable": gui.add_button("Untraversable", color="red"),
            "Can't tell": gui.add_button("Can't tell", color="gray"),
            "Skip": gui.add_button("Skip", color="gray"),
            "Undo": gui.add_button("Undo", color="yellow"),
        }
        comment = gui.add_text("Comment", initial_value="")
        message = gui.add_markdown("")
        status = gui.add_markdown("")
    panel.dock_left()
    panel.set_width(PANEL_WIDTH_PX)
    commands = {
        name: gui.add_command(name, description=f"hotkey {key}", hotkey=key)
        for name, key in HOTKEYS.items()
    }
    return EdgePanel(
        panel, title, image_a, image_b, comment, buttons, commands, status, message, verdict,
        labels, model_a, model_b,
    )  # fmt: skip


def wire_actions(panel: EdgePanel, act: Callable[[str], None]) -> None:
    """Call ``act(button name)`` on a click or its hotkey."""
    for name, button in panel.buttons.items():

        def on_click(_event: viser.GuiEvent[viser.GuiButtonHandle], name: str = name) -> None:
            act(name)

        button.on_click(on_click)
    for name, command in panel.commands.items():

        def on_trigger(_event: viser.CommandEvent, name: str = name) -> None:
            act(name)

        command.on_trigger(on_trigger)


__all__ = [
    "CAMERA_WIDTH_PX",
    "HOTKEYS",
    "LABEL_BUTTONS",
    "PANEL_WIDTH_PX",
    "DecodedImages",
    "EdgeImages",
    "EdgePanel",
    "build_edge_panel",
    "render_edge",
    "wire_actions",
]
