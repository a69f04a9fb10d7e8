"""Which session each machine is running: a small JSON file beside the session ledger.

The ledger knows sessions, not machines. ``StartCorrection`` binds the new session to its
machine here (``{"rh1": "ses-..."}``, written to a temporary file and renamed over the old one, so
a crash leaves the old file or the new one); a restarted OPC UA server reads it and restores each
machine's variables from that session in the ledger.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

from api.settings import Settings, SettingsError


def bindings_path(settings: Settings) -> Path:
    """``opcua_bindings_path``, or ``<database file>.opcua.json`` beside the database."""
    if settings.opcua_bindings_path is not None:
        return settings.opcua_bindings_path
    db = settings.database_path
    return db.with_name(db.name + ".opcua.json")


class Bindings:
    """Machine name -> session id, kept in a JSON file."""

    def __init__(self, path: Path) -> None:
        self.path = path
        self._sessions: dict[str, str] = {}
        if path.exists():
            try:
                data = json.loads(path.read_text())
            except (OSError, ValueError) as exc:
                raise SettingsError(f"OPC UA bindings file {path}: unreadable ({exc})") from None
            if not isinstance(data, dict) or not all(
                isinstance(k, str) and isinstance(v, str) for k, v in data.items()
            ):
                raise SettingsError(f"OPC UA bindings file {path}: not a JSON object of strings")
            self._sessions = data

    def get(self, machine: str) -> str | None:
        return self._sessions.get(machine)

    def bind(self, machine: str, session_id: str) -> None:
        """Bind ``machine`` to ``session_id`` and write the file (durably) before returning."""
        self._sessions[machine] = session_id
        self.path.parent.mkdir(parents=True, exist_ok=True)
        tmp = self.path.with_name(self.path.name + ".tmp")
        with tmp.open("w") as f:
            json.dump(self._sessions, f, indent=1, sort_keys=True)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, self.path)
