"""Files the service sends (job results, the viewer, examples, vendor scripts) without reading them for a HEAD.

HeadAsGetMiddleware hands the routes a GET (FastAPI routes declare GET only) and drops the body; a plain
FileResponse would still read and send the whole file for the middleware to drop. These read the flag it
leaves in the request state and send the headers alone, as FileResponse and StaticFiles do for a real HEAD.
"""

from __future__ import annotations

from fastapi.responses import FileResponse
from fastapi.staticfiles import StaticFiles
from starlette.types import Receive, Scope, Send


def _as_head(scope: Scope) -> Scope:
    return {**scope, "method": "HEAD"} if scope.get("state", {}).get("head") else scope


class FileOrHeadResponse(FileResponse):
    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        await super().__call__(_as_head(scope), receive, send)


class StaticFilesOrHead(StaticFiles):
    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        await super().__call__(_as_head(scope), receive, send)
