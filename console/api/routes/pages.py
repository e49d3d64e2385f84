"""The landing page at ``/`` and offline API docs at ``/docs`` (no CDN: the console runs without network)."""

import html
from pathlib import Path

from fastapi import APIRouter, Request
from fastapi.responses import HTMLResponse

from console import __version__

router = APIRouter(include_in_schema=False)


def render(web_dir: Path, name: str, **values: str) -> str:
    """The page ``name`` from ``web_dir`` with each ``{{key}}`` replaced by its HTML-escaped value."""
    text = (web_dir / name).read_text(encoding="utf-8")
    for key, value in values.items():
        text = text.replace("{{" + key + "}}", html.escape(value, quote=True))
    return text


@router.get("/", response_class=HTMLResponse)
def landing(request: Request) -> str:
    state = request.app.state
    return render(state.web_dir, "index.html", viewer_url=state.viewer_url, version=__version__)


@router.get("/docs", response_class=HTMLResponse)
def docs(request: Request) -> str:
    return render(request.app.state.web_dir, "docs.html", version=__version__)
