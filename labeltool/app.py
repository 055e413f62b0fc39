"""The labeling app: a viser server whose clients label a map's edges, gated by a token."""

from __future__ import annotations

import logging
import threading
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field

import numpy as np
import viser

from labeltool.auth import TokenGate, check_token_policy
from labeltool.evidence import read_evidence
from labeltool.panels.confusion_view import ConfusionTab, build_confusion_tab
from labeltool.panels.edge_view import (
    LABEL_BUTTONS,
    DecodedImages,
    EdgePanel,
    build_edge_panel,
    render_edge,
    wire_actions,
)
from labeltool.panels.map_view import (
    MapLegend,
    MapView,
    Pick,
    agreement_colours,
    build_map_legend,
    build_map_view,
    edge_sources,
    source_colours,
)
from labeltool.panels.queue import QueuePanel, build_queue_panel, map_choice
from labeltool.review import build_review, describe_agreement, human_majority, review_figure
from labeltool.session import (
    DEFAULT_LEASE_S,
    ClientSession,
    Labeler,
    MapContext,
    SessionBook,
    StoreLeases,
    read_predictions,
)
from labeltool.site_review import site_confusions
from topomap.errors import ConfigError, StoreError, TopomapError
from topomap.queue import QueueKind, labelable_mask, probability_array
from topomap.store.records import MapInfo
from topomap.store.store import ORACLE_ANNOTATOR, Store

logger = logging.getLogger(__name__)

MAP_REDRAW_MAX_EDGES = 50_000
"""Maps up to this size redraw their edge colours after every label; larger ones on request."""


@dataclass(frozen=True, slots=True)
class AppConfig:
    """How ``topomap label`` serves."""

    host: str = "127.0.0.1"
    """Address to bind; anything but loopback needs ``token``."""
    port: int = 8080
    map: str | None = None
    """Map to open first (default: the first by name)."""
    annotator: str = "annotator"
    """Name stored with every label (each browser can change it)."""
    queue: QueueKind = QueueKind.FRONTIER
    token: str | None = None
    """Secret each browser must enter before it sees anything from the store."""
    model: str | None = None
    """Model whose predictions drive the uncertain and disagreement queues and the review."""
    lease_s: float = DEFAULT_LEASE_S
    """How long an offered edge stays reserved for its annotator."""

    def __post_init__(self) -> None:
        check_token_policy(self.host, self.token)
        if not 0 <= self.port <= 65535:
            raise ConfigError(f"port={self.port} must be in 0..65535")
        if not self.annotator.strip() or self.annotator == ORACLE_ANNOTATOR:
            raise ConfigError(
                f"annotator={self.annotator!r}: give a person's name (not empty, not "
                f"{ORACLE_ANNOTATOR!r}, which is reserved for the simulator's ground truth)"
            )
        if not self.lease_s > 0:
            raise ConfigError(f"lease_s={self.lease_s} must be > 0")


@dataclass(slots=True)
class _ClientUi:
    edge: EdgePanel
    controls: QueuePanel
    map_view: MapView
    legend: MapLegend
    confusion: ConfusionTab
    labels_since_redraw: int = 0
    gate: list[viser.GuiInputHandle[str] | viser.GuiButtonHandle] = field(default_factory=list)


class LabelApp:
    """One labeling server over one store.

    Clients connect with a browser; each gets its own GUI and scene, built only after its
    token is accepted, and a :class:`~labeltool.session.ClientSession`. Callbacks stay thin:
    they call :class:`~labeltool.session.Labeler` and update the client's handles.
    """

    def __init__(self, store: Store, config: AppConfig) -> None:
        maps = store.list_maps()
        if not maps:
            raise StoreError(f"{store.target} has no maps; ingest a recording first")
        if config.map is not None:
            self._first_map = store.get_map(config.map)
        else:
            self._first_map = maps[0]
        if config.model is not None:  # fail at start, naming the models there are
            store.edge_predictions(self._first_map.id, config.model)
        self.store = store
        self.config = config
        self.gate = TokenGate(config.token)
        self.labeler = Labeler(store, StoreLeases(store), config.lease_s)
        self.sessions = SessionBook()
        self._contexts: dict[int, MapContext] = {}
        self._ui: dict[int, _ClientUi] = {}
        self._lock = threading.Lock()
        self._stopped = threading.Event()
        self.images = DecodedImages()
        self._prefetch = ThreadPoolExecutor(max_workers=1, thread_name_prefix="prefetch")
        self.server = viser.ViserServer(host=config.host, port=config.port, verbose=False)
        self.server.gui.configure_theme(control_width="large", show_share_button=False)
        self.server.on_client_connect(self._on_connect)
        self.server.on_client_disconnect(self._on_disconnect)
        logger.info(
            "labeling map %r of %s at %s (queue %s)",
            self._first_map.name,
            store.target,
            self.url,
            config.queue.value,
        )

    @property
    def port(self) -> int:
        """The port actually bound (viser moves on when the asked one is taken)."""
        return int(self.server.get_port())

    @property
    def url(self) -> str:
        """Where browsers connect."""
        return f"http://{self.config.host}:{self.port}"

    def context(self, info: MapInfo) -> MapContext:
        """The map loaded for labeling (once per server)."""
        with self._lock:
            found = self._contexts.get(info.id)
        if found is not None:
            return found
        built = self.store.load_built(info.id)
        if built is None:
            raise StoreError(f"map {info.name!r} has no nodes yet")
        context = MapContext(info, built.topo)
        with self._lock:
            self._contexts.setdefault(info.id, context)
        return context

    # ------------------------------------------------------------ lifecycle

    def serve_forever(self) -> None:
        """Block until :meth:`stop` (or Ctrl-C in the CLI)."""
        self._stopped.wait()

    def stop(self) -> None:
        """Stop serving."""
        self._stopped.set()
        self._prefetch.shutdown(wait=False, cancel_futures=True)
        self.server.stop()

    def _on_connect(self, client: viser.ClientHandle) -> None:
        if not self.gate.is_required:
            self._start(client)
            return
        gui = client.gui
        modal = gui.add_modal("Access token")
        with modal:
            gui.add_markdown("Enter the access token to start labeling.")
            token = gui.add_text("Token", initial_value="")
            enter = gui.add_button("Enter token")
            verdict = gui.add_markdown("")

        @enter.on_click
        def _(_event: viser.GuiEvent[viser.GuiButtonHandle]) -> None:
            if not self.gate.accepts(token.value):
                logger.warning("client %d entered a wrong token", client.client_id)
                verdict.content = "Wrong token."
                return
            modal.close()
            self._start(client)

    def _on_disconnect(self, client: viser.ClientHandle) -> None:
        session = self.sessions.pop(client.client_id)
        with self._lock:
            self._ui.pop(client.client_id, None)
        if session is not None:
            self.labeler.release(session)

    def _start(self, client: viser.ClientHandle) -> None:
        context = self.context(self._first_map)
        session = ClientSession(
            client_id=client.client_id,
            annotator=self.config.annotator,
            context=context,
            queue=self.config.queue,
            model=self.config.model,
            is_authorized=True,
        )
        self.sessions.add(session)
        controls = build_queue_panel(
            client,
            self.store.list_maps(),
            context.info,
            session.annotator,
            session.queue,
            session.model,
        )
        edge_panel = build_edge_panel(client)
        confusion = build_confusion_tab(client, edge_panel.panel)
        map_view = build_map_view(client, context.topo, lambda hit: self._on_pick(client, hit))
        legend = build_map_legend(client)
        ui = _ClientUi(edge_panel, controls, map_view, legend, confusion)
        with self._lock:
            self._ui[client.client_id] = ui
        wire_actions(edge_panel, lambda name: self.act(client, name))
        self._wire_controls(client, ui)
        self._redraw_map(session, ui)
        self.labeler.next_edge(session)
        self._show(client, session, ui, "")

    # ------------------------------------------------------------- actions

    def act(self, client: viser.ClientHandle, name: str) -> None:
        """Handle a button or hotkey: a label state, ``Skip`` or ``Undo``."""
        session = self.sessions.get(client.client_id)
        with self._lock:
            ui = self._ui.get(client.client_id)
        if session is None or ui is None or not session.is_authorized:
            return
        try:
            message = self._apply(session, ui, name)
        except TopomapError as err:  # e.g. the store went away; the user sees why
            logger.warning("client %d: %s failed: %s", client.client_id, name, err)
            message = f"Not saved: {err}"
        self._show(client, session, ui, message)
        if ui.labels_since_redraw and session.context.topo.num_edges <= MAP_REDRAW_MAX_EDGES:
            self._redraw_map(session, ui)

    def _apply(self, session: ClientSession, ui: _ClientUi, name: str) -> str:
        if name in LABEL_BUTTONS:
            state = LABEL_BUTTONS[name]
            assert state is not None  # every label button has a state
            result = self.labeler.submit(session, state, ui.edge.comment.value.strip())
            if result is None:
                message = "No edge to label."
            else:
                message = f"Saved label {result[0]} ({name})."
                ui.labels_since_redraw += 1
        elif name == "Skip":
            self.labeler.skip(session)
            message = "Skipped."
        elif name == "Undo":
            edge = self.labeler.undo(session)
            message = "Nothing to undo." if edge is None else f"Undid the label of edge {edge}."
            ui.labels_since_redraw += 1
        else:
            raise ValueError(f"unknown action {name!r}")
        return message

    def _show(
        self, client: viser.ClientHandle, session: ClientSession, ui: _ClientUi, message: str
    ) -> None:
        edge = session.current_edge
        images = evidence = None
        if edge is not None:
            images = render_edge(self.store, session.context, edge, self.images)
            evidence = read_evidence(
                self.store,
                session.context,
                edge,
                session.model,
                is_review=session.queue is QueueKind.DISAGREEMENT,
            )
        elif session.queue is QueueKind.UNCERTAIN and session.model is None:
            message = (
                f"{message} The uncertain queue ranks edges by a model's predictions: "
                "choose a model in the Model box."
            ).strip()
        status = self.labeler.status(session).describe()
        with client.atomic():
            ui.edge.show(images, status, message, evidence)
            ui.map_view.highlight(edge)
        if session.upcoming and not self._stopped.is_set():
            self._prefetch.submit(self.images.warm, self.store, session.context, session.upcoming)

    def _redraw_map(self, session: ClientSession, ui: _ClientUi) -> None:
        topo = session.context.topo
        labels = self.store.labels(session.context.info.id)
        probabilities = None
        if session.model:
            probabilities = probability_array(
                read_predictions(self.store, session.context.info.id, session.model),
                topo.num_edges,
            )
        human = human_majority(labels)
        if ui.legend.is_agreement:
            colours, counts = agreement_colours(topo, human, probabilities)
            ui.legend.show(counts)
        else:
            colours = source_colours(edge_sources(topo, human, probabilities))
            ui.legend.show(None)
        ui.map_view.draw_colours(colours)
        ui.labels_since_redraw = 0

    def _on_pick(self, client: viser.ClientHandle, hit: Pick) -> None:
        session = self.sessions.get(client.client_id)
        with self._lock:
            ui = self._ui.get(client.client_id)
        if session is None or ui is None:
            return
        edge = hit.edge
        if hit.node is not None:
            topo = session.context.topo
            touching = np.flatnonzero(
                ((topo.edges[:, 0] == hit.node) | (topo.edges[:, 1] == hit.node))
                & labelable_mask(topo)
            )
            edge = int(touching[0]) if len(touching) else None
        if edge is None:
            return
        is_open = self.labeler.open_edge(session, edge)
        message = "" if is_open else f"Edge {edge} is being labelled by someone else."
        self._show(client, session, ui, message)

    def _wire_controls(self, client: viser.ClientHandle, ui: _ClientUi) -> None:
        controls = ui.controls

        @controls.annotator.on_update
        def _(_event: viser.GuiEvent[viser.GuiTextHandle]) -> None:
            session = self.sessions.get(client.client_id)
            name = controls.annotator.value.strip()
            if session is None or not name or name == ORACLE_ANNOTATOR:
                return
            self.labeler.release(session)
            session.annotator = name
            session.history.clear()
            self.labeler.next_edge(session)
            self._show(client, session, ui, f"Labeling as {name}.")

        @controls.queue.on_update
        def _(_event: viser.GuiEvent[viser.GuiDropdownHandle[str]]) -> None:
            session = self.sessions.get(client.client_id)
            if session is None:
                return
            session.queue = QueueKind.parse(controls.queue.value)
            session.skipped.clear()
            self.labeler.next_edge(session)
            self._show(client, session, ui, f"Queue: {session.queue.value}.")

        @controls.model.on_update
        def _(_event: viser.GuiEvent[viser.GuiTextHandle]) -> None:
            session = self.sessions.get(client.client_id)
            if session is None:
                return
            model = controls.model.value.strip() or None
            if model is not None:
                try:
                    read_predictions(self.store, session.context.info.id, model)
                except StoreError as err:
                    ui.edge.message.content = str(err)
                    return
            session.model = model
            if session.queue in (QueueKind.UNCERTAIN, QueueKind.DISAGREEMENT):
                self.labeler.next_edge(session)  # these queues rank by the model
            self._redraw_map(session, ui)
            self._show(client, session, ui, f"Model: {model or 'none'}.")

        @ui.legend.colouring.on_update
        def _(_event: viser.GuiEvent[viser.GuiDropdownHandle[str]]) -> None:
            session = self.sessions.get(client.client_id)
            if session is not None:
                self._redraw_map(session, ui)

        @ui.confusion.refresh.on_click
        def _(_event: viser.GuiEvent[viser.GuiButtonHandle]) -> None:
            session = self.sessions.get(client.client_id)
            if session is None:
                return
            sites = (
                site_confusions(self.store, self.store.list_maps(), session.model)
                if session.model
                else None
            )
            ui.confusion.show(sites, session.model)

        @controls.site.on_update
        def _(_event: viser.GuiEvent[viser.GuiDropdownHandle[str]]) -> None:
            options = [
                map_choice(m) for m in self.store.list_maps() if m.site == controls.site.value
            ]
            controls.map.options = options
            if options:
                controls.map.value = options[0]  # type: ignore[misc]  # viser setter

        @controls.map.on_update
        def _(_event: viser.GuiEvent[viser.GuiDropdownHandle[str]]) -> None:
            self._switch_map(client, ui, controls.map.value)

        @controls.refresh_review.on_click
        def _(_event: viser.GuiEvent[viser.GuiButtonHandle]) -> None:
            session = self.sessions.get(client.client_id)
            if session is None:
                return
            info = session.context.info
            probabilities = (
                read_predictions(self.store, info.id, session.model) if session.model else None
            )
            review = build_review(
                info.name, self.store.labels(info.id), session.model, probabilities
            )
            controls.review_plot.figure = review_figure(review)
            controls.review_text.content = describe_agreement(review)

    def _switch_map(self, client: viser.ClientHandle, ui: _ClientUi, choice: str) -> None:
        session = self.sessions.get(client.client_id)
        if session is None or map_choice(session.context.info) == choice:
            return
        found = [m for m in self.store.list_maps() if map_choice(m) == choice]
        if not found:
            return
        self.labeler.release(session)
        context = self.context(found[0])
        replacement = ClientSession(
            client_id=session.client_id,
            annotator=session.annotator,
            context=context,
            queue=session.queue,
            model=session.model,
            is_authorized=True,
        )
        self.sessions.add(replacement)
        client.scene.reset()
        ui.map_view = build_map_view(client, context.topo, lambda hit: self._on_pick(client, hit))
        self._redraw_map(replacement, ui)
        self.labeler.next_edge(replacement)
        self._show(client, replacement, ui, f"Map {found[0].name}.")


__all__ = ["MAP_REDRAW_MAX_EDGES", "AppConfig", "LabelApp"]
