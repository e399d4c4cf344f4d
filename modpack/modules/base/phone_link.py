"""A websocket client of the phone server, as the phone page is one: for the bench and tests.

websockets' synchronous client reads its socket on a thread of its own while the caller
writes on another. Over TLS 1.3 with Python before 3.13 that is two threads in one OpenSSL
connection at once, which OpenSSL does not support: measured here, one connection in 150 to
300 on a loaded host lost its upgrade request (the server never saw it, and the client then
hung joining its reading thread); with TLS 1.2, none in 600. This client runs websockets'
asyncio client on an event loop of its own, so every TLS read and write happens on that one
thread; the caller's calls are handed over to it. The server side is asyncio already.
"""

from __future__ import annotations

import asyncio
import concurrent.futures
import ssl
import threading
from typing import Any, Coroutine, Iterator, Optional

from websockets.asyncio.client import connect
from websockets.exceptions import ConnectionClosed, ConnectionClosedOK

CALL_TIMEOUT_S = 30.0  # s a send or a close may take on a loaded host


async def _cancel_the_rest() -> None:
    """Every other task of the loop cancelled and finished (no task is left pending at its close)."""
    tasks = [t for t in asyncio.all_tasks() if t is not asyncio.current_task()]
    for task in tasks:
        task.cancel()
    await asyncio.gather(*tasks, return_exceptions=True)


class PhoneLink:
    """A connected websocket: `send`, `recv`, iteration, `close`; a context manager.

    A refused connection raises websockets' InvalidStatus (its `response.status_code`), a
    connection that does not open within `open_timeout` s raises TimeoutError."""

    def __init__(self, url: str, ssl_context: Optional[ssl.SSLContext], open_timeout: float = 10.0):
        self._loop = asyncio.new_event_loop()
        self._lock = threading.Lock()
        self._stopped = False  # the loop is stopping or stopped: calls end as a closed connection
        self._pending: set[concurrent.futures.Future] = set()
        self._thread = threading.Thread(target=self._loop.run_forever, name="phone-link", daemon=True)
        self._thread.start()
        try:
            self._ws = self._call(self._open(url, ssl_context, open_timeout), open_timeout + 5.0)
        except BaseException:
            self._stop_loop()
            raise

    @staticmethod
    async def _open(url: str, ssl_context, open_timeout: float):
        return await connect(url, ssl=ssl_context, open_timeout=open_timeout)

    def _call(self, coro: Coroutine[Any, Any, Any], timeout: Optional[float]) -> Any:
        """`coro` run on the link's loop; after `close` (a reader thread still iterating, say)
        ConnectionClosedOK, never a wait on a loop that no longer runs."""
        with self._lock:
            if self._stopped:
                coro.close()
                raise ConnectionClosedOK(None, None)
            future = asyncio.run_coroutine_threadsafe(coro, self._loop)
            self._pending.add(future)
        try:
            return future.result(timeout)
        except concurrent.futures.TimeoutError:
            future.cancel()
            raise TimeoutError(f"the phone link did not answer within {timeout:.0f} s") from None
        except concurrent.futures.CancelledError:
            if self._stopped:  # cancelled by the close
                raise ConnectionClosedOK(None, None) from None
            raise
        finally:
            with self._lock:
                self._pending.discard(future)

    def send(self, text: str) -> None:
        self._call(self._ws.send(text), CALL_TIMEOUT_S)

    def recv(self, timeout: Optional[float] = None) -> str:
        """The next message; TimeoutError after `timeout` s (None: wait), ConnectionClosed at the end."""
        return self._call(self._recv(timeout), None if timeout is None else timeout + 5.0)

    async def _recv(self, timeout: Optional[float]) -> str:
        return await asyncio.wait_for(self._ws.recv(), timeout)

    def __iter__(self) -> Iterator[str]:
        while True:
            try:
                yield self.recv()
            except ConnectionClosed:
                return

    def close(self) -> None:
        if self._stopped:
            return
        try:
            self._call(self._ws.close(), CALL_TIMEOUT_S)
        finally:
            self._stop_loop()

    def _stop_loop(self) -> None:
        """Stop the loop; a call still waiting on it (it will not run now) ends as a closed connection."""
        with self._lock:
            self._stopped = True
            waiting = list(self._pending)
        if self._thread.is_alive():
            try:
                asyncio.run_coroutine_threadsafe(_cancel_the_rest(), self._loop).result(CALL_TIMEOUT_S)
            except (concurrent.futures.TimeoutError, RuntimeError):
                pass
        self._loop.call_soon_threadsafe(self._loop.stop)
        self._thread.join(CALL_TIMEOUT_S)
        for future in waiting:
            if not future.done():
                future.set_exception(ConnectionClosedOK(None, None))
        if not self._thread.is_alive():
            self._loop.close()

    def __enter__(self) -> "PhoneLink":
        return self

    def __exit__(self, *exc) -> None:
        self.close()
