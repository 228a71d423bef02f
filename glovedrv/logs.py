"""Where the daemon's log goes: the journal under systemd, else a rotating file in the user's state dir.

- Run by the systemd --user unit (``glovedrv service install``), stdout and stderr are the
  journal (systemd sets ``JOURNAL_STREAM``): read it with ``journalctl --user -u glovedrv.service``.
- Otherwise ``glovedrv run`` also appends its log to :func:`default_log_file`:
  ``$GLOVEDRV_HOME/glovedrv.log`` when GLOVEDRV_HOME is set, else
  ``$XDG_STATE_HOME/glovedrv/glovedrv.log`` (default ``~/.local/state/glovedrv/glovedrv.log``),
  rotated at :data:`MAX_BYTES` with :data:`BACKUPS` old files (``glovedrv.log.1`` ...).

``glovedrv status`` shows the running daemon's log location (``log`` in its status).
"""

from __future__ import annotations

import contextlib
import logging
import logging.handlers
import os
from collections.abc import Iterator, Mapping
from pathlib import Path

MAX_BYTES = 1_000_000
BACKUPS = 3
FORMAT = "%(asctime)s %(levelname)s %(name)s: %(message)s"
JOURNAL_HINT = "journald (`journalctl --user -u {unit}`)"


def state_dir(environ: Mapping[str, str] | None = None) -> Path:
    env = os.environ if environ is None else environ
    if env.get("GLOVEDRV_HOME"):
        return Path(env["GLOVEDRV_HOME"])
    base = env.get("XDG_STATE_HOME") or str(Path.home() / ".local" / "state")
    return Path(base) / "glovedrv"


def default_log_file(environ: Mapping[str, str] | None = None) -> Path:
    return state_dir(environ) / "glovedrv.log"


def under_journald(environ: Mapping[str, str] | None = None) -> bool:
    """True when stderr is connected to the systemd journal (systemd sets JOURNAL_STREAM then)."""
    env = os.environ if environ is None else environ
    return bool(env.get("JOURNAL_STREAM"))


def unit_for(instance: str) -> str:
    return "glovedrv.service" if instance == "glovedrv" else f"glovedrv-{instance}.service"


def describe_default(instance: str = "glovedrv") -> str:
    """Where a daemon started now would log, for messages."""
    return f"{default_log_file()} (the service: {JOURNAL_HINT.format(unit=unit_for(instance))})"


@contextlib.contextmanager
def daemon_log(choice: str | None, instance: str = "glovedrv") -> Iterator[str]:
    """Inside the block the root logger also writes to the log file; yields where the log is, in words.

    ``choice``: None = the default (the journal under systemd, else :func:`default_log_file`),
    ``"none"`` = stderr only, anything else = that file.
    """
    if choice is None and under_journald():
        yield JOURNAL_HINT.format(unit=unit_for(instance))
        return
    if choice == "none":
        yield "stderr only (--log-file none)"
        return
    path = Path(choice).expanduser() if choice else default_log_file()
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        handler = logging.handlers.RotatingFileHandler(path, maxBytes=MAX_BYTES, backupCount=BACKUPS,
                                                       encoding="utf-8")
    except OSError as e:
        logging.getLogger(__name__).warning("cannot write the log file %s (%s); logging to stderr only",
                                            path, e.strerror or e)
        yield "stderr only"
        return
    handler.setFormatter(logging.Formatter(FORMAT))
    root = logging.getLogger()
    root.addHandler(handler)
    try:
        yield str(path)
    finally:
        root.removeHandler(handler)
        handler.close()
