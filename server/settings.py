"""Server settings: command-line values win over RECONCELL_* environment variables over defaults."""

from __future__ import annotations

import ipaddress
import os
from dataclasses import dataclass, field, replace
from pathlib import Path

DEFAULT_DB = "sqlite:///reconcell.db"  # the same default as `reconcell serve --db`
LOOPBACK_NAMES = {"localhost", "ip6-localhost"}


def is_loopback(host: str) -> bool:
    if host in LOOPBACK_NAMES:
        return True
    try:
        return ipaddress.ip_address(host.strip("[]")).is_loopback
    except ValueError:
        return False  # a host name we cannot vouch for counts as "exposed"


class SettingsError(ValueError):
    """The settings would start an unsafe or impossible server; the message says why."""


@dataclass(frozen=True)
class Settings:
    host: str = "127.0.0.1"
    port: int = 8000
    viser_port: int = 8080
    db_url: str = DEFAULT_DB
    token: str | None = None
    #: the scene the cell starts in (a TASK_SCENES key)
    initial_task: str = "free"
    cell_mode: str = "realtime"
    #: "process": the 1 kHz loop runs in a child process (core.cell.process.ProcessCell) and shares
    #: no GIL with the server's threads; "thread": in this process (core.cell.Cell)
    cell_isolation: str = "process"
    #: False runs without the viser 3D view (API tests, benchmarks of the REST path alone)
    viewer: bool = True
    #: extra browser origins allowed besides the dashboard's own (e.g. a reverse proxy)
    extra_origins: tuple[str, ...] = field(default_factory=tuple)
    #: the exception-context model file; None: the one the project ships
    #: (core/exceptions/cli.py DEFAULT_MODEL)
    exception_model: str | None = None
    #: more exception-context model files beside it, each for the task it was trained on (an
    #: insertion object, the ring): server/services/exceptions.py picks a record's by its task
    exception_models: tuple[str, ...] = ()
    #: this cell's name in a shared knowledge base: a restart closes only its own interrupted
    #: recordings (core.exceptions.knowledge.KnowledgeBase.mark_incomplete_on_start)
    cell_name: str = "cell-0"

    @classmethod
    def from_env(cls, env: dict[str, str] | None = None, **overrides) -> "Settings":
        """Defaults < RECONCELL_HOST/PORT/VISER_PORT/DB/TOKEN < explicit (non-None) overrides."""
        env = os.environ if env is None else env
        s = cls()
        from_env = {
            "host": env.get("RECONCELL_HOST"),
            "port": env.get("RECONCELL_PORT"),
            "viser_port": env.get("RECONCELL_VISER_PORT"),
            "db_url": env.get("RECONCELL_DB"),
            "token": env.get("RECONCELL_TOKEN"),
        }
        vals = {k: v for k, v in from_env.items() if v not in (None, "")}
        vals.update({k: v for k, v in overrides.items() if v is not None})
        for k in ("port", "viser_port"):
            if k in vals:
                try:
                    vals[k] = int(vals[k])
                except (TypeError, ValueError):
                    raise SettingsError(f"{k} must be an integer, got {vals[k]!r}") from None
        return replace(s, **vals)

    def validate(self) -> "Settings":
        for k in ("port", "viser_port"):
            v = getattr(self, k)
            if not 0 <= v <= 65535:  # 0: pick a free port (tests)
                raise SettingsError(f"{k} must be within 0..65535, got {v}")
        if self.port and self.port == self.viser_port:
            raise SettingsError(f"port and viser_port must differ, both are {self.port}")
        if not is_loopback(self.host) and not self.token:
            raise SettingsError(
                f"refusing to bind {self.host!r} (not localhost) without a token: "
                "pass --token or set RECONCELL_TOKEN")
        if self.token is not None and len(self.token) < 8:
            raise SettingsError("the token must be at least 8 characters long")
        return self

    @property
    def auth_required(self) -> bool:
        return bool(self.token)

    def dashboard_origins(self, port: int | None = None) -> set[str]:
        """Browser origins of the dashboard itself: the only ones allowed to call and connect."""
        port = self.port if port is None else port
        hosts = {self.host}
        if is_loopback(self.host):
            hosts |= {"127.0.0.1", "localhost", "[::1]"}
        if self.host in ("0.0.0.0", "::"):
            hosts |= {"127.0.0.1", "localhost"}
        origins = {f"http://{h}:{port}" for h in hosts}
        return origins | set(self.extra_origins)


def sqlite_path(db_url: str) -> Path | None:
    """The file of a sqlite URL (None for other databases or in-memory)."""
    if not db_url.startswith("sqlite:///"):
        return None
    p = db_url.removeprefix("sqlite:///")
    return None if p in ("", ":memory:") else Path(p)
