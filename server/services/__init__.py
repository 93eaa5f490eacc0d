"""The server's services, one per resource, around one door to the cell.

    CellDoor (door.py)      submit, snapshot, events, telemetry ring; the scene; the occupant
    EventBus (bus.py)       publish an event in one call; /ws/events forwards them
    RunService (runs.py)    start/abort/list runs, their telemetry
    FaultService (faults.py) fixture offsets and scene resets
    GuidanceService (guidance.py) operator input for a guidance program
    StrategyService (strategies.py) the exception loop: strategy or operator, resume (issue 10)
    CorrectionService (corrections.py) operator corrections recorded into the knowledge base
    LearningService (learning.py) learning jobs and learned presets (issue 11)
    Monitor (monitor.py)    polls the cell's events and hands them to the services

No service calls another: what they share lives in the door. ``Services`` wires them up and is
what ``app.state.service`` holds.
"""

from __future__ import annotations

from typing import Any, Callable

from core.exceptions.knowledge import KnowledgeBase
from core.tasks.context import load as load_context_model
from core.tasks.knowledge import TaskKnowledge
from server.db import Database
from server.replay_view import ReplayView
from server.services.bus import EventBus
from server.services.catalog import skill_registry, skills
from server.services.corrections import CorrectionService
from server.services.door import CellDoor
from server.services.episode import Episodes
from server.services.exceptions import ExceptionService
from server.services.faults import FaultService
from server.services.guidance import GuidanceService
from server.services.learning import LearningService
from server.services.monitor import Monitor
from server.services.recorder import RecorderService
from server.services.retention import RetentionService
from server.services.runs import RunService
from server.services.strategies import StrategyService
from server.services.tasks import TaskService
from server.settings import Settings

__all__ = ["Services", "skill_registry", "skills", "CellDoor", "EventBus"]


class Services:
    def __init__(self, settings: Settings, db: Database, cell_factory: Callable[[Any], Any] | None = None):
        self.settings, self.db = settings, db
        self.bus = EventBus()
        self.door = CellDoor(settings, cell_factory, self.bus)
        self.runs = RunService(self.door, db)
        self.faults = FaultService(self.door, db)
        self.guidance = GuidanceService(self.door)
        self.exceptions = ExceptionService(self.door, db, settings.exception_model, settings.exception_models)
        #: the knowledge base of strategies, in the server's database (several cells may share it)
        self.kb = KnowledgeBase(settings.db_url, cell=settings.cell_name)
        self.episodes = Episodes()
        self.strategies = StrategyService(self.door, db, self.kb, self.episodes)
        self.corrections = CorrectionService(self.door, db, self.kb, self.episodes)
        self.guidance.target_filter = self.corrections.clamp_target
        #: task runs (issue 22): each step's attempt an ordinary run of the run service; task-step
        #: corrections in the knowledge base's database (its kb_task_* tables)
        self.tasks = TaskService(self.door, db, self.runs, TaskKnowledge(settings.db_url), load_context_model())
        #: later resources (learning) append themselves here. Exceptions come before the loop
        #: (strategies), the loop before runs: a failed run's exception is filed, then the loop
        #: takes the run over (the event goes no further) or the run service closes it
        replay = ReplayView(settings.host, settings.viser_port + 1 if settings.viser_port else 0) \
            if settings.viewer else None
        self.recorder = RecorderService(self.door, db, self.runs.store, replay)
        self.retention = RetentionService(db)
        self.handlers: list = [self.recorder.state_log, self.retention,  # they claim no event: first
                               self.exceptions, self.strategies, self.corrections, self.runs, self.faults,
                               self.guidance]
        #: learning jobs (issue 11): roll-outs in worker processes, never this cell
        self.learning = LearningService(db.engine, self.bus)
        self.monitor = Monitor(self.door, self.handlers)
        self.viewer_port: int | None = None  # set by the app once the 3D view listens

    @property
    def cell(self):
        return self.door.cell

    def start(self) -> None:
        self.runs.recover_interrupted()
        self.tasks.recover_interrupted()
        self.kb.mark_incomplete_on_start()  # this cell's recordings a crash interrupted
        self.exceptions.start()  # the context model loads in the background (the first exception waits)
        self.door.start()
        self.monitor.start()
        self.learning.start()  # jobs a crash left running become interrupted; learned presets listed

    def stop(self) -> None:
        """Abort what runs, store it, stop the cell; nothing an operator recorded is lost."""
        self.learning.stop()  # its workers end now; the job stays resumable
        self.tasks.stop()  # the step's run is aborted and stored with the task run
        self.runs.abort_for_shutdown()
        self.monitor.stop()
        self.runs.close_leftover()
        self.door.stop()
        self.exceptions.stop()
        self.recorder.stop()
        self.kb.close()
        self.tasks.kb.close()
