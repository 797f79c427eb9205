"""The viewer (GET /), the API documentation pages and the example utterance: every asset from the service
itself (three.js, Swagger UI, ReDoc under /static/vendor), so all of it works with no internet."""

from __future__ import annotations

from pathlib import Path

from fastapi import APIRouter, HTTPException
from fastapi.openapi.docs import get_redoc_html, get_swagger_ui_html
from fastapi.responses import HTMLResponse

from app.api.deps import RuntimeDep
from app.api.file_responses import FileOrHeadResponse

STATIC = Path(__file__).resolve().parent.parent / "static"
EXAMPLES = {"speech.wav": "audio/wav", "words.json": "application/json", "words.TextGrid": "text/plain"}
router = APIRouter(include_in_schema=False)


@router.get("/")
async def viewer() -> FileOrHeadResponse:
    return FileOrHeadResponse(STATIC / "viewer" / "index.html", media_type="text/html")


@router.get("/docs")
async def swagger_ui() -> HTMLResponse:
    return get_swagger_ui_html(openapi_url="/openapi.json", title="Speech-Gesture GAN API",
                               swagger_js_url="/static/vendor/swagger-ui/swagger-ui-bundle.js",
                               swagger_css_url="/static/vendor/swagger-ui/swagger-ui.css",
                               swagger_favicon_url="/static/viewer/favicon.svg")


@router.get("/redoc")
async def redoc() -> HTMLResponse:
    return get_redoc_html(openapi_url="/openapi.json", title="Speech-Gesture GAN API",
                          redoc_js_url="/static/vendor/redoc/redoc.standalone.js",
                          redoc_favicon_url="/static/viewer/favicon.svg", with_google_fonts=False)


@router.get("/examples/{name}")
async def example(name: str, runtime: RuntimeDep) -> FileOrHeadResponse:
    """The example utterance and its transcripts (GESTURE_EXAMPLES_DIR), for the viewer's "try the example"."""
    path = runtime.settings.examples_dir / name
    if name not in EXAMPLES or not path.is_file():
        raise HTTPException(404, f"There is no example {name[:60]!r}; the examples are {', '.join(EXAMPLES)} "
                                 "(GESTURE_EXAMPLES_DIR).")  # problem+json with the one "not-found" code
    return FileOrHeadResponse(path, media_type=EXAMPLES[name])
