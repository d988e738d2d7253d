"""The background threads of the SITL helpers (the GCS link, the simulated gimbal, the ship's reports):
each runs its ``_run`` on a daemon thread until its stop event is set."""
from __future__ import annotations

import threading


def start_thread(target, name: str) -> threading.Thread:
    """``target`` on a started daemon thread called ``name``."""
    thread = threading.Thread(target=target, name=name, daemon=True)
    thread.start()
    return thread


def stop_thread(stop: threading.Event, thread: threading.Thread | None, timeout_s: float = 2.0) -> None:
    """Sets ``stop`` and waits up to ``timeout_s`` for ``thread`` to end (None: it never started)."""
    stop.set()
    if thread is not None:
        thread.join(timeout=timeout_s)


def close_quietly(conn) -> None:
    """Closes a pymavlink connection (None: none), whose socket the peer may already have closed."""
    if conn is None:
        return
    try:
        conn.close()
    except Exception:  # noqa: BLE001 - a socket SITL closed first
        pass
