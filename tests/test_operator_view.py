"""The operator view: its HTTP contract, and end to end in a real headless browser."""

import json
import os
import shutil
import threading
import urllib.error
import urllib.request
from dataclasses import replace
from pathlib import Path

import pytest

from nvp_hri.app.events import Event
from nvp_hri.errors import ConfigError
from nvp_hri.feedback.web.server import OperatorView

CHROMIUM = "/usr/bin/chromium"
DOCS = Path(__file__).resolve().parents[1] / "docs"


def _get(url):
    with urllib.request.urlopen(url, timeout=5) as r:
        return r.status, r.read()


def _post(url, body):
    req = urllib.request.Request(url, data=json.dumps(body).encode(), method="POST",
                                 headers={"Content-Type": "application/json"})
    with urllib.request.urlopen(req, timeout=5) as r:
        return r.status, json.loads(r.read())


def test_every_url_needs_the_token_and_buttons_do_what_the_words_do():
    pressed = []
    with OperatorView(on_command=pressed.append) as view:
        base = f"http://127.0.0.1:{view.port}"
        assert view.url.startswith(base + "/?token=") and len(view.token) >= 20
        for path in ("/", "/state", "/frame.png", "/events"):
            with pytest.raises(urllib.error.HTTPError) as exc:
                _get(base + path + "?token=wrong")
            assert exc.value.code == 403
        status, page = _get(view.url)
        assert status == 200 and b'id="stop"' in page
        assert _post(f"{base}/command?token={view.token}", {"word": "stop"}) == (200, {"ok": True, "word": "stop"})
        with pytest.raises(urllib.error.HTTPError) as exc:
            _post(f"{base}/command?token={view.token}", {"word": "launch"})
        assert exc.value.code == 400
        view(Event("utterance", 1.0, {"text": "pick this", "source": "speech", "prompt": "Point at it."}))
        state = json.loads(_get(f"{base}/state?token={view.token}")[1])
        assert state["heard"][-1]["text"] == "pick this" and state["commands"] == ["stop"]
        view(Event("waiting", 2.0, {"reason": "the perception node is gone"}))  # the distributed form
        state = json.loads(_get(f"{base}/state?token={view.token}")[1])
        assert state["prompt"] == "Waiting: the perception node is gone"
        assert state["aim"] is None
        view(Event("aim", 3.0, {"text": "aims along forearm (71 %), 5 targets confirmed; asks within 3°"}))
        state = json.loads(_get(f"{base}/state?token={view.token}")[1])
        assert state["aim"].startswith("aims along forearm")
    assert pressed == ["stop"]
    with pytest.raises(ConfigError):
        OperatorView(port=70000)


def test_a_wider_host_is_warned_about(capsys):
    with OperatorView(host="127.0.0.2"):
        pass
    assert "WARNING" in capsys.readouterr().err


@pytest.mark.skipif(not Path(CHROMIUM).exists(), reason="needs Debian's chromium (apt-get install chromium)")
def test_the_page_follows_a_run_and_its_stop_button_halts_the_arm(tmp_path):
    sync_api = pytest.importorskip("playwright.sync_api")
    from nvp_hri.app.demo import DemoConfig, DemoSession
    from nvp_hri.sim.scenarios import load_scenarios

    view = OperatorView().start()
    session = DemoSession(replace(DemoConfig(), realtime=1.0), observers=[view])
    view.on_command = session.command
    result = {}
    runner = threading.Thread(target=lambda: result.setdefault("rec", session.run(load_scenarios()["S2"], 3)))
    args = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
            "--disable-background-networking", "--disable-component-update", "--disable-sync"]
    try:
        with sync_api.sync_playwright() as p:
            ctx = p.chromium.launch_persistent_context(str(tmp_path / "profile"), executable_path=CHROMIUM,
                                                       args=args, headless=True, viewport={"width": 1280, "height": 800})
            page = ctx.new_page()
            page.goto(view.url)
            page.wait_for_function("document.getElementById('conn').textContent === 'live'", timeout=15000)
            page.evaluate("""() => { window.seen = [];
                new MutationObserver(() => { const i = document.getElementById('target').dataset.index;
                  if (i !== '' && window.seen[window.seen.length - 1] !== i) window.seen.push(i); })
                .observe(document.getElementById('target'), {attributes: true, childList: true, subtree: true}); }""")
            runner.start()
            # The cup is highlighted: the page says "confirm" and draws the camera image.
            page.wait_for_selector('#state[data-state="approval"]', timeout=30000)
            page.wait_for_function("document.getElementById('camera').naturalWidth === 640", timeout=15000)
            page.screenshot(path=str(tmp_path / "view.png"))
            # Then the plate: the highlighted target changes, then the arm moves.
            page.wait_for_selector('#state[data-state="executing"]', timeout=30000)
            seen = page.evaluate("window.seen")
            assert len(seen) >= 2 and len(set(seen)) >= 2, seen
            heard = page.inner_text("#heard")
            assert "and put it there" in heard and "pick this" in heard
            assert "cross-check passed" in page.inner_text("#verdict")
            # While the arm moves, the page names what it acts on, not where the hand points now.
            moving = page.inner_text("#target")
            assert moving.startswith("pick #") and " → place #" in moving, moving
            page.wait_for_timeout(800)  # the image with the planned path is drawn on the view's own thread
            page.screenshot(path=str(tmp_path / "view-executing.png"))
            page.click("#stop")
            runner.join(60)
            page.wait_for_function("document.getElementById('execution').dataset.ok === 'false'", timeout=15000)
            assert "stopped" in page.inner_text("#execution")
            ctx.close()
    finally:
        view.close()
        runner.join(60)
    rec = result["rec"]
    assert not rec.success and "stopped on request" in (rec.failure or "")
    steps = rec.executions[-1]["steps_done"]
    assert steps < 9  # halted partway: the S2 plan has more steps than that
    if os.environ.get("NVP_HRI_UPDATE_DOCS"):  # refresh the screenshots in docs/ (docs/feedback.md shows them)
        shutil.copy(tmp_path / "view.png", DOCS / "operator-view.png")
        shutil.copy(tmp_path / "view-executing.png", DOCS / "operator-view-executing.png")


@pytest.mark.parametrize("word", ["confirm", "cancel"])
def test_the_confirm_and_cancel_buttons_are_heard_like_the_words(word):
    from nvp_hri.app.demo import DemoSession
    from nvp_hri.sim.scenarios import load_scenarios

    events = []
    session = DemoSession()

    def press_on_first_target(ev):
        events.append(ev)
        if ev.kind == "target" and ev.data["target"] is not None and ev.data["action"] and not any(
                e.kind == "utterance" and e.data["source"] == "button" for e in events):
            session.command(word)

    session.observers.append(press_on_first_target)
    rec = session.run(load_scenarios()["S1"], 2)
    heard = [(e.data["text"], e.data["source"]) for e in events if e.kind == "utterance"]
    assert heard[:2] == [("pick this up", "speech"), (word, "button")]
    kinds = [e.kind for e in events]
    button = next(i for i, e in enumerate(events) if e.kind == "utterance" and e.data["source"] == "button")
    if word == "confirm":  # the button locked the target before the spoken "confirm" came
        assert kinds[button + 1] == "approval" and rec.success
    else:  # what was said so far is dropped: the spoken "confirm" and "done" find no action
        assert "approval" not in kinds and not rec.success and "never completed" in rec.failure


def test_mask_edges_drawn_from_each_masks_box_match_the_whole_frame_erosion():
    """The view outlines each object by the inner edge of its mask; eroding only the mask's box
    gives the same pixels as eroding the whole frame, masks touching the border included."""
    import numpy as np
    from scipy import ndimage

    from nvp_hri.feedback.draw import mask_edge

    rng = np.random.default_rng(0)
    for _ in range(200):
        mask = np.zeros((60, 80), bool)
        y, x = rng.integers(-10, 60), rng.integers(-10, 80)
        mask[max(0, y):y + rng.integers(1, 30), max(0, x):x + rng.integers(1, 30)] = True
        mask &= rng.random(mask.shape) < 0.97  # holes
        got = np.zeros_like(mask)
        edge = mask_edge(mask)
        if edge is not None:
            got[edge[0]] = edge[1]
        assert (got == (mask & ~ndimage.binary_erosion(mask, iterations=2))).all()
    assert mask_edge(np.zeros((4, 4), bool)) is None
