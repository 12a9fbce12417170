"""Server-sent events: the overview's snapshot once a period, and the live tail as it grows."""

from __future__ import annotations

import asyncio
from collections.abc import AsyncIterator
from typing import Annotated

from fastapi import APIRouter, Depends, HTTPException, Query, Request
from fastapi.responses import StreamingResponse

from .access import Caller, api_reader
from .api import Responses, dumps

router = APIRouter()
SSE: Responses = {200: {"content": {"text/event-stream": {}}}, 503: {"description": "too many open streams"}}
TAIL_POLL_S = 0.5


def _sse(event: str, data: str, event_id: int | None = None) -> str:
    head = f"id: {event_id}\n" if event_id is not None else ""
    return f"{head}event: {event}\ndata: {data}\n\n"


async def _until_closed(request: Request) -> bool:
    return request.app.state.dash.stopping.is_set() or await request.is_disconnected()


def _slot(request: Request) -> None:
    if not request.app.state.dash.streams.take():
        raise HTTPException(503, "too many open event streams; try again later", headers={"Retry-After": "10"})


class _Slotted:
    """The stream's body: gives its slot back once, when it ends or is dropped unstarted."""

    def __init__(self, request: Request, body: AsyncIterator[str]):
        self._streams = request.app.state.dash.streams
        self._body = body
        self._given = False

    def _give(self) -> None:
        if not self._given:
            self._given = True
            self._streams.give()

    def __aiter__(self) -> AsyncIterator[str]:
        return self._run()

    async def _run(self) -> AsyncIterator[str]:
        try:
            async for chunk in self._body:
                yield chunk
        finally:
            self._give()

    def __del__(self) -> None:
        self._give()


def _respond(request: Request, body: AsyncIterator[str]) -> StreamingResponse:
    return StreamingResponse(
        _Slotted(request, body), media_type="text/event-stream", headers={"Cache-Control": "no-store"}
    )


@router.get("/api/stream", tags=["live"], response_class=StreamingResponse, responses=SSE)
async def stream(request: Request, _: Caller = Depends(api_reader)) -> StreamingResponse:
    """text/event-stream of `snapshot` events (the same JSON as /api/state), one a stream period."""
    dash = request.app.state.dash
    _slot(request)

    async def gen() -> AsyncIterator[str]:
        yield "retry: 2000\n\n"
        while not await _until_closed(request):
            yield _sse("snapshot", dumps(dash.snapshot()))
            await asyncio.sleep(dash.settings.stream_period_s)

    return _respond(request, gen())


@router.get("/api/tail/stream", tags=["live"], response_class=StreamingResponse, responses=SSE)
async def tail_stream(
    request: Request,
    type: Annotated[str | None, Query(max_length=64)] = None,
    topic: Annotated[str | None, Query(max_length=256)] = None,
    source: Annotated[str | None, Query(max_length=128)] = None,
    after: Annotated[int, Query(ge=0)] = 0,
    _: Caller = Depends(api_reader),
) -> StreamingResponse:
    """text/event-stream of `event` entries of the live tail matching the filters (as /api/tail)."""
    dash = request.app.state.dash
    _slot(request)

    async def gen() -> AsyncIterator[str]:
        last = after
        yield "retry: 2000\n\n"
        while not await _until_closed(request):
            with dash.lock:
                entries = dash.state.tail.query(after=last, type_=type, topic=topic, source=source, limit=200)
                newest = dash.state.tail.last_seq
            for e in entries:
                yield _sse("event", dumps(e.view()), e.seq)
            last = max(last, newest)
            await asyncio.sleep(TAIL_POLL_S)

    return _respond(request, gen())
