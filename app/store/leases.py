"""Participant leases: which server process serves a participant, as dialect-neutral SQL.

A lease is one row per participant: its holder (``owner``, a process's name) and when it
expires on the database's clock. Taking it is one ``INSERT ... ON CONFLICT DO UPDATE ...
WHERE`` (both SQLite and PostgreSQL), which succeeds only when the row is absent, ours,
expired, or held by a process known to be dead, so two processes can never both hold it.
"""

from __future__ import annotations

import os
import socket
from dataclasses import dataclass

from sqlalchemy import Connection, bindparam, text

from app.store.engine import now_sql


def process_owner(tag: str) -> str:
    """This process's name in the lease table: host, pid and a random tag (pids are reused)."""
    return f"{socket.gethostname()[:80]}:{os.getpid()}:{tag}"


def holder_is_dead(owner: str) -> bool:
    """A holder on this machine whose process is gone: its lease needs no waiting for."""
    try:
        host, pid_s, _ = owner.rsplit(":", 2)
        pid = int(pid_s)
    except ValueError:
        return False
    if host != socket.gethostname()[:80] or pid == os.getpid():
        return False
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return True
    except PermissionError:
        return False
    return False


@dataclass(frozen=True)
class LeaseState:
    taken: bool
    holder: str | None = None
    refused: bool = False


def take(conn: Connection, pid: str, owner: str, ttl: float, mode: str) -> LeaseState:
    """Take the lease if free, ours, expired or held by a dead local process; else ask its holder."""
    now = now_sql(conn)
    row = conn.execute(
        text(f"SELECT owner, expires_at < {now} AS expired, wanted_by, answer FROM leases WHERE participant_id = :p"), {"p": pid}
    ).first()
    if row is not None and row.owner != owner and row.answer == "refused" and row.wanted_by is None:
        conn.execute(text("UPDATE leases SET answer = NULL WHERE participant_id = :p AND owner = :o"), {"p": pid, "o": row.owner})
        return LeaseState(False, row.owner, refused=True)
    dead = row.owner if (row is not None and not row.expired and holder_is_dead(row.owner)) else ""
    got = conn.execute(
        text(
            "INSERT INTO leases (participant_id, owner, expires_at) VALUES (:p, :o, "
            f"{now} + :ttl) ON CONFLICT (participant_id) DO UPDATE SET owner = :o, expires_at = {now} + :ttl, "
            "wanted_by = NULL, want_mode = NULL, answer = NULL "
            f"WHERE leases.owner = :o OR leases.expires_at < {now} OR leases.owner = :dead"
        ),
        {"p": pid, "o": owner, "ttl": ttl, "dead": dead},
    ).rowcount
    if got == 1:
        return LeaseState(True, owner)
    if mode != "peek":
        conn.execute(
            text("UPDATE leases SET wanted_by = :o, want_mode = :m, answer = NULL WHERE participant_id = :p AND owner <> :o"),
            {"p": pid, "o": owner, "m": mode},
        )
    holder = conn.execute(text("SELECT owner FROM leases WHERE participant_id = :p"), {"p": pid}).scalar()
    return LeaseState(False, holder)


def renew(conn: Connection, owner: str, ttl: float) -> None:
    conn.execute(text(f"UPDATE leases SET expires_at = {now_sql(conn)} + :ttl WHERE owner = :o"), {"o": owner, "ttl": ttl})


def held(conn: Connection, owner: str) -> dict[str, str | None]:
    """The participants this process holds, each with the mode another process asked for (or None)."""
    rows = conn.execute(text("SELECT participant_id, wanted_by, want_mode FROM leases WHERE owner = :o"), {"o": owner})
    return {r.participant_id: (r.want_mode if r.wanted_by is not None else None) for r in rows}


def release(conn: Connection, owner: str, pid: str | None = None) -> int:
    """Give up one lease (or all of this process's): the next process takes it at once."""
    if pid is None:
        return conn.execute(text("DELETE FROM leases WHERE owner = :o"), {"o": owner}).rowcount
    return conn.execute(text("DELETE FROM leases WHERE owner = :o AND participant_id = :p"), {"o": owner, "p": pid}).rowcount


def refuse(conn: Connection, owner: str, pid: str) -> None:
    """Answer a second tab's request under the `refuse` rule: the lease stays here."""
    conn.execute(
        text("UPDATE leases SET wanted_by = NULL, want_mode = NULL, answer = 'refused' WHERE owner = :o AND participant_id = :p"),
        {"o": owner, "p": pid},
    )


def held_for_write(conn: Connection, owner: str, pids: list[str]) -> set[str]:
    """Of `pids`, those whose lease `owner` holds, locked against a take-over until the
    transaction ends (PostgreSQL's FOR SHARE): rows written in it are the holder's."""
    stmt = text("SELECT participant_id FROM leases WHERE owner = :o AND participant_id IN :pids FOR SHARE")
    return {r[0] for r in conn.execute(stmt.bindparams(bindparam("pids", expanding=True)), {"o": owner, "pids": pids})}
