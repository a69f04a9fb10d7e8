"""Running the OPC UA face: beside HTTP (the app's lifespan) or alone (``roadheader opcua``).

Both build the service with ``api.main.create_app``, so the OPC UA face has the same store,
worker pools and settings as the HTTP service: one process, one ledger, one set of workers.
"""

from __future__ import annotations

import asyncio
import signal
from collections.abc import AsyncIterator
from contextlib import asynccontextmanager

from api.opcua.server import OpcUaFace, check_settings
from api.sessions import SessionService
from api.settings import Settings


async def start_opcua(sessions: SessionService, settings: Settings) -> OpcUaFace:
    """An OPC UA server over ``sessions``, listening (``stop()`` it)."""
    face = OpcUaFace(sessions, settings)
    await face.start()
    return face


@asynccontextmanager
async def opcua_face(sessions: SessionService, settings: Settings) -> AsyncIterator[OpcUaFace]:
    """An OPC UA server over ``sessions``, listening until the block ends."""
    face = await start_opcua(sessions, settings)
    try:
        yield face
    finally:
        await face.stop()


async def serve_opcua(settings: Settings, stop: asyncio.Event | None = None) -> None:
    """The service without HTTP: workers, store and the OPC UA server, until SIGINT/SIGTERM
    (or ``stop`` is set)."""
    from api.main import create_app  # the app module imports this one's package lazily

    check_settings(settings)  # before the store opens and the workers start
    app = create_app(settings.model_copy(update={"opcua_with_http": False}))
    # listening first: a taken port is refused before any worker process starts
    try:
        face = await start_opcua(app.state.sessions, settings)
    except BaseException:
        app.state.store.close()  # the lifespan that would close it does not run
        raise
    stop = stop or asyncio.Event()
    loop = asyncio.get_running_loop()
    for sig in (signal.SIGINT, signal.SIGTERM):
        loop.add_signal_handler(sig, stop.set)
    try:
        async with app.router.lifespan_context(app):
            print(f"roadheader opcua: listening on {face.endpoint}", flush=True)
            try:
                await stop.wait()
            finally:
                await face.stop()  # no new request reaches the workers while they stop
    finally:
        await face.stop()
        for sig in (signal.SIGINT, signal.SIGTERM):
            loop.remove_signal_handler(sig)
