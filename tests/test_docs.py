"""The docs site: it builds in strict mode (a warning or a broken link is an error), and its
pages render in a real browser with the navigation and the search box. Skipped without the
`docs` extra (MkDocs), and the browser check without Chromium."""

from __future__ import annotations

import functools
import shutil
import subprocess
import sys
import threading
from collections.abc import Iterator
from http.server import SimpleHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path

import gymnasium as gym
import matplotlib.pyplot as plt
import numpy as np
import pytest

import sim

ROOT = Path(__file__).resolve().parents[1]
CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")
FLAGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
         "--disable-background-networking", "--disable-component-update", "--disable-sync"]


@pytest.fixture(scope="module")
def site(tmp_path_factory: pytest.TempPathFactory) -> Path:
    pytest.importorskip("mkdocs")
    pytest.importorskip("mkdocstrings")
    out = tmp_path_factory.mktemp("site")
    build = subprocess.run([sys.executable, "-m", "mkdocs", "build", "--strict", "-d", str(out)],
                           cwd=ROOT, capture_output=True, text=True,
                           env={"NO_MKDOCS_2_WARNING": "1", "PATH": "/usr/bin:/bin"})
    assert build.returncode == 0, build.stderr
    return out


def test_the_site_builds_strictly_with_every_page(site):
    for page in ("index.html", "getting-started/index.html", "world/index.html",
                 "detectors/index.html",
                 "outputs/index.html", "api/index.html"):
        assert (site / page).is_file(), page
    api = (site / "api" / "index.html").read_text(encoding="utf-8")
    for anchor in ("detection.experiment.ExperimentConfig", "detection.experiment.run_experiment",
                   "detection.results.ExperimentResults", "sim.opponents.register_opponent"):
        assert f'id="{anchor}"' in api, anchor


@pytest.fixture(scope="module")
def served(site: Path) -> Iterator[str]:
    """The site on a local HTTP server (its search needs a page served, not a file)."""
    handler = functools.partial(SimpleHTTPRequestHandler, directory=str(site))
    server = ThreadingHTTPServer(("127.0.0.1", 0), handler)
    thread = threading.Thread(target=server.serve_forever, daemon=True)
    thread.start()
    yield f"http://127.0.0.1:{server.server_address[1]}"
    server.shutdown()
    server.server_close()


def _browser(args: list[str], tmp_path: Path) -> subprocess.CompletedProcess:
    return subprocess.run([CHROMIUM, *FLAGS, f"--user-data-dir={tmp_path / 'profile'}", *args],
                          capture_output=True, text=True, timeout=120)


@pytest.mark.skipif(CHROMIUM is None, reason="no Chromium (apt-get install chromium)")
@pytest.mark.parametrize("page", ["index.html", "api/index.html"])
def test_pages_render_in_a_browser_with_navigation_and_search(served, page, tmp_path):
    url = f"{served}/{page}"
    dom = _browser(["--dump-dom", "--virtual-time-budget=5000", url], tmp_path).stdout
    assert 'class="md-nav' in dom and 'class="md-search__input' in dom
    assert "Detectors and their signals" in dom and "API reference" in dom
    shot = tmp_path / "page.png"
    _browser([f"--screenshot={shot}", "--window-size=1280,900", "--virtual-time-budget=5000",
              url], tmp_path)
    pixels = plt.imread(shot)[:, :, :3].mean(axis=2)  # brightness, 0 to 1
    # The header's right half is plain blue but for the search box drawn in it.
    assert pixels[12:36, 640:].std() > 0.02, pixels[12:36, 640:].std()
    assert pixels[100:800, 280:980].std() > 0.05  # and the page's text below it


def test_the_worlds_picture_is_what_the_env_renders():
    env = gym.make(sim.ENV_ID, opponent="clockwise", render_mode="rgb_array")
    env.reset(seed=3)
    for _ in range(20):
        env.step(4)
    picture = plt.imread(ROOT / "docs" / "images" / "world.png")[:, :, :3]
    assert ((picture * 255).round().astype(np.uint8) == env.render()).all()
