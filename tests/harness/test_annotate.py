"""`playfusion annotate`, tested as a person uses it and as an attacker would try it:

- Debian's Chromium, driven by Playwright (tests/browser/annotate.mjs), opens a bundled kitchen
  recording, sees a frame and the plot, adds two segments with the keyboard and one by accepting
  proposals, types their instructions, undoes and redoes, reloads and finds them; `dataset import` then
  takes the saved file with exactly those segments.
- Proposals against the kitchen generator's own labels (which the tool never sees).
- Paths outside the recordings, a symlink out of a recording's folder and an oversize body are refused.
- A truncated bag and a bag without images show an error on the page and in the log; the server lives.
"""

import http.client
import json
import os
import pathlib
import shutil
import socket
import subprocess
import sys
import time

import pytest
import yaml

ROOT = pathlib.Path(__file__).resolve().parents[2]
BUNDLE = ROOT / "tests" / "data" / "kitchen_play"
BROWSER = ROOT / "tests" / "browser"
sys.path.insert(0, str(ROOT / "tests" / "harness"))


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class Server:
    def __init__(self, playfusion_bin, recordings, annotations, *extra):
        self.port = free_port()
        env = dict(os.environ)
        env.pop("LD_LIBRARY_PATH", None)
        args = [str(playfusion_bin), "annotate", *map(str, recordings), "--annotations", str(annotations), "--port", str(self.port), *extra]
        self.proc = subprocess.Popen(args, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        deadline = time.time() + 60
        while time.time() < deadline:
            if self.proc.poll() is not None:
                raise AssertionError(f"annotate exited: {self.proc.stderr.read()}")
            try:
                self.get("/api/state")
                return
            except OSError:
                time.sleep(0.2)
        raise AssertionError("annotate did not answer within 60 s")

    @property
    def url(self):
        return f"http://127.0.0.1:{self.port}/"

    def request(self, method, path, body=None, headers=None):
        c = http.client.HTTPConnection("127.0.0.1", self.port, timeout=10)
        c.request(method, path, body=body, headers=headers or {})
        r = c.getresponse()
        data = r.read()
        c.close()
        return r.status, data

    def get(self, path):
        return self.request("GET", path)

    def state(self):
        status, data = self.get("/api/state")
        assert status == 200
        return json.loads(data)

    def stop(self) -> str:
        self.proc.terminate()
        try:
            _, err = self.proc.communicate(timeout=10)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            _, err = self.proc.communicate()
        return err


@pytest.fixture
def server(playfusion_bin, tmp_path):
    servers = []

    def start(recordings, annotations=None, *extra):
        s = Server(playfusion_bin, recordings, annotations or tmp_path / "annotations.yaml", *extra)
        servers.append(s)
        return s

    yield start
    for s in servers:
        if s.proc.poll() is None:
            s.stop()


def test_a_person_labels_a_recording_in_a_real_browser_and_dataset_import_takes_it(server, run, tmp_path):
    ann = tmp_path / "labels.yaml"
    s = server([BUNDLE / "kitchen_0003"], ann)
    out = tmp_path / "browser"
    out.mkdir()
    p = subprocess.run(["node", str(BROWSER / "annotate.mjs"), s.url, str(out)], capture_output=True, text=True, timeout=180)
    assert p.returncode == 0, p.stderr
    report = json.loads(p.stdout.strip().splitlines()[-1])
    print(f"scripted labelling of 3 segments: {report['steps']['label_ms']} ms (whole session {report['steps']['total_ms']} ms)")
    assert report["frame"] == [32, 32], "a decoded frame is on the page"
    assert report["plot_pixels"] > 5000, "the joint and gripper plot is drawn"
    assert report["page_errors"] == []
    want = ["open the sliding cabinet", "turn on the light switch", "turn the top burner knob"]
    assert report["after_undo"] == want[:2] and report["after_redo"] == want
    assert [x["instruction"] for x in report["after_reload"]] == want, "segments survive a reload"
    assert (out / "annotate.png").stat().st_size > 10_000
    shutil.copy(out / "annotate.png", tmp_path / "annotate.png")
    saved = yaml.safe_load(ann.read_text())["segments"]
    assert [x["instruction"] for x in saved] == want and all(x["bag"] == "kitchen_0003" for x in saved)
    assert [(x["start"], x["end"]) for x in saved[:2]] == [(1.0, 6.0), (10.0, 14.0)]
    proposals = [p["t_s"] for p in s.state()["recordings"][0]["proposals"]]
    assert any(abs(saved[2]["start"] - t) < 1e-3 for t in proposals) and any(abs(saved[2]["end"] - t) < 1e-3 for t in proposals)
    # dataset import reads the saved file, with exactly these segments.
    cfg = yaml.safe_load((BUNDLE / "dataset.yaml").read_text())
    cfg.update(bags=[str(BUNDLE / "kitchen_0003")], annotations=str(ann))
    (tmp_path / "dataset.yaml").write_text(yaml.safe_dump(cfg))
    p = run("dataset", "import", "--config", str(tmp_path / "dataset.yaml"), "--out", str(tmp_path / "cache"))
    assert p.returncode == 0, p.stderr
    segs = json.loads((tmp_path / "cache" / "kitchen_0003" / "index.json").read_text())["segments"]
    assert [x["instruction"] for x in segs] == want
    t0 = json.loads((tmp_path / "cache" / "kitchen_0003" / "index.json").read_text())["t0_s"]
    assert t0 is not None
    for got, s_ in zip(segs, saved):
        assert abs(got["end"] - got["start"] - (s_["end"] - s_["start"]) / 0.1) <= 1


def test_proposals_cover_the_kitchen_generators_boundaries(server, tmp_path):
    bags = sorted(BUNDLE.glob("kitchen_0*"))
    s = server(bags, tmp_path / "x.yaml", "--suggest", "false")
    truth = yaml.safe_load((BUNDLE / "annotations.yaml").read_text())["segments"]
    hit = total = proposals = 0
    minutes = 0.0
    for rec in s.state()["recordings"]:
        ts = [p["t_s"] for p in rec["proposals"]]
        bounds = {round(x["start"], 2) for x in truth if x["bag"] == rec["name"]} | {
            round(x["end"], 2) for x in truth if x["bag"] == rec["name"]
        }
        total += len(bounds)
        hit += sum(any(abs(b - t) <= 0.5 for t in ts) for b in bounds)
        proposals += len(ts)
        minutes += rec["duration_s"] / 60
    print(
        f"proposals: {hit}/{total} = {hit / total:.0%} of true boundaries within 0.5 s; {proposals} proposals = {proposals / total:.1f}x the boundaries, {proposals / minutes:.0f} a minute"
    )
    assert hit / total >= 0.7, "measured 78 % (28 of 36) on the bundled play"
    assert proposals / total <= 6.0, "measured 5.1x"


def test_paths_outside_the_recordings_and_oversize_bodies_are_refused(server, tmp_path):
    outside = tmp_path / "outside"
    outside.mkdir()
    linked = tmp_path / "linked_0003"
    linked.mkdir()
    shutil.copy(BUNDLE / "kitchen_0003" / "metadata.yaml", linked / "metadata.yaml")
    shutil.copy(BUNDLE / "kitchen_0003" / "kitchen_0003.mcap", outside / "kitchen_0003.mcap")
    (linked / "kitchen_0003.mcap").symlink_to(outside / "kitchen_0003.mcap")
    escaping = tmp_path / "escaping_0003"
    escaping.mkdir()
    meta = (BUNDLE / "kitchen_0003" / "metadata.yaml").read_text().replace("- kitchen_0003.mcap", "- ../outside/kitchen_0003.mcap")
    assert "../outside" in meta
    (escaping / "metadata.yaml").write_text(meta)
    s = server([BUNDLE / "kitchen_0003", linked, escaping], tmp_path / "a.yaml", "--suggest", "false")
    for path in [
        "/../../etc/passwd",
        "/%2e%2e/%2e%2e/etc/passwd",
        "/etc/passwd",
        "//etc/passwd",
        "/api/../../etc/passwd",
        "/tests/data/kitchen_play/kitchen_0003/metadata.yaml",
    ]:
        status, body = s.get(path)
        assert 400 <= status < 500, f"{path}: {status}"
        assert b"root:" not in body
    state = s.state()
    assert "outside the recording's folder" in state["recordings"][1]["error"], "the symlink out is not followed"
    assert "outside the bag's folder" in state["recordings"][2]["error"], "metadata.yaml naming a file outside is refused"
    assert s.get("/api/frame?rec=1&cam=0&t=1.0")[0] == 404
    assert s.get("/api/frame?rec=0&cam=0&t=1.0")[0] == 200
    assert s.get("/api/frame?rec=0&cam=7&t=1.0")[0] == 404
    assert s.get("/api/frame?rec=0&cam=0&t=nan")[0] == 400
    status, _ = s.request("PUT", "/api/annotations", body=b"{" + b" " * (5 << 20) + b"}", headers={"content-type": "application/json"})
    assert status == 413, "a body over the bound is refused"
    status, body = s.request("PUT", "/api/annotations", body=b'{"segments": 3}', headers={"content-type": "application/json"})
    assert 400 <= status < 500 and b"not a segments document" in body
    assert not (tmp_path / "a.yaml").exists(), "nothing was saved by the refused requests"


def test_bad_recordings_show_an_error_on_the_page_and_in_the_log(server, tmp_path):
    from play_bag import PlayBag

    cut = tmp_path / "truncated.mcap"
    data = (BUNDLE / "kitchen_0003" / "kitchen_0003.mcap").read_bytes()
    cut.write_bytes(data[: len(data) // 2])
    blind = tmp_path / "no_images"
    with PlayBag(blind, topics=("joint_states",)) as bag:
        for k in range(50):
            bag.joint_state(10**9 + k * 20_000_000, ["j1"], [k * 0.01])
    s = server([cut, blind, BUNDLE / "kitchen_0003"], tmp_path / "b.yaml", "--suggest", "false")
    recs = s.state()["recordings"]
    assert "truncated or corrupt" in recs[0]["error"]
    assert "no camera topic" in recs[1]["error"]
    assert recs[2]["error"] is None and s.get("/api/frame?rec=2&cam=0&t=2.0")[0] == 200
    assert s.proc.poll() is None, "the server keeps serving"
    log = s.stop()
    assert "truncated or corrupt" in log and "no camera topic" in log
