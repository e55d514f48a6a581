"""Model events (from worker threads) as Qt signals on the GUI thread.

The operator model calls its subscribers from its own threads (and from the caller's, for
``AspectRequested``); a widget may only be touched from the GUI thread.  ``ModelBridge``
lives on the GUI thread: it re-emits each event through a queued connection, then
dispatches it by type to one signal, so the widgets connect to ``updateApplied`` and
friends and never run on a worker thread.
"""

from __future__ import annotations

from PySide6.QtCore import QObject, Qt, Signal, Slot

from station.operator.events import (
    AspectRequested,
    ErrorComputed,
    LinkState,
    ReplayFinished,
    SceneFailed,
    SceneLoaded,
    SceneProgress,
    UpdateApplied,
    UpdateFailed,
)
from station.operator.model import OperatorModel

__all__ = ["ModelBridge"]


class ModelBridge(QObject):
    """Subscribes to ``model`` and turns its events into signals on this object's thread."""

    _incoming = Signal(object)  # emitted from any thread, delivered queued
    aspectRequested = Signal(object)  #: Aspect
    updateApplied = Signal(object)  #: UpdateApplied
    updateFailed = Signal(str)
    errorComputed = Signal(object)  #: ErrorComputed
    sceneProgress = Signal(str, float)
    sceneLoaded = Signal(str)
    sceneFailed = Signal(str)
    linkState = Signal(object)  #: LinkState
    replayFinished = Signal(str, int)
    anyEvent = Signal(object)

    def __init__(self, model: OperatorModel, parent: QObject | None = None) -> None:
        super().__init__(parent)
        self.model = model
        self._incoming.connect(self._dispatch, Qt.ConnectionType.QueuedConnection)
        self._unsubscribe = model.subscribe(self._incoming.emit)

    def detach(self) -> None:
        """Stop listening to the model (the window is closing)."""
        self._unsubscribe()

    @Slot(object)
    def _dispatch(self, event: object) -> None:
        self.anyEvent.emit(event)
        if isinstance(event, AspectRequested):
            self.aspectRequested.emit(event.aspect)
        elif isinstance(event, UpdateApplied):
            self.updateApplied.emit(event)
        elif isinstance(event, UpdateFailed):
            self.updateFailed.emit(event.message)
        elif isinstance(event, ErrorComputed):
            self.errorComputed.emit(event)
        elif isinstance(event, SceneProgress):
            self.sceneProgress.emit(event.stage, event.fraction)
        elif isinstance(event, SceneLoaded):
            self.sceneLoaded.emit(event.name)
        elif isinstance(event, SceneFailed):
            self.sceneFailed.emit(event.message)
        elif isinstance(event, LinkState):
            self.linkState.emit(event)
        elif isinstance(event, ReplayFinished):
            self.replayFinished.emit(event.path, event.commands)
