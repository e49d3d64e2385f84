"""The landing page and offline docs: links to the 3D console and docs, nothing loaded from elsewhere."""

from __future__ import annotations

import re
from pathlib import Path

from api_fake_world import TOKEN
from fastapi.testclient import TestClient

from console.api import create_app
from console.api.app import WEB_DIR


def test_landing_links_the_console_and_the_docs(anon):
    r = anon.get("/")
    assert r.status_code == 200
    assert r.headers["content-type"].startswith("text/html")
    page = r.text
    assert 'href="http://127.0.0.1:8080"' in page
    assert 'href="/docs"' in page and 'href="/openapi.json"' in page
    assert "{{" not in page


def test_the_viewer_url_is_escaped(loop, experiments):
    app = create_app(loop, token=TOKEN, viewer_url='http://x/"><script>', experiments=experiments)
    with TestClient(app) as c:
        page = c.get("/").text
    assert '"><script>' not in page
    assert "http://x/&quot;&gt;&lt;script&gt;" in page


def test_docs_render_offline(anon):
    r = anon.get("/docs")
    assert r.status_code == 200
    assert "/openapi.json" in r.text


def test_no_page_loads_anything_from_another_host():
    for path in Path(WEB_DIR).iterdir():
        text = path.read_text(encoding="utf-8")
        # every absolute URL is the viewer placeholder or the shown example address; none is a resource
        assert not re.search(r'(src|href)\s*=\s*["\']https?://', text), path.name
        assert "@import" not in text and "cdn" not in text.lower(), path.name
