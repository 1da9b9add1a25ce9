"""``puppetcap data fetch cmu`` against a real HTTP server on the loopback interface.

The server serves a CMU-layout copy (``subjects/NN/NN.asf``, ``subjects/NN/NN_MM.amc``)
of the shared data's ASF/AMC files made in ``tmp_path``. It honours ``Range`` requests
(206 / 416), logs every request, and can be told to drop a connection after N bytes
(once), or to ignore ranges, so resuming is exercised for real.
"""

from __future__ import annotations

import itertools
import shutil
import socket
import threading
from collections.abc import Iterator
from dataclasses import dataclass, field
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path

import pytest

from puppetcap.cli import main
from puppetcap.data.cmu_index import INDEX_NAME, read_cmu_index, read_labels
from puppetcap.data.errors import DataError, HttpStatusError
from puppetcap.data.fetch import download, fetch_cmu, part_path, plan_downloads


@dataclass
class ServerState:
    root: Path
    requests: list[tuple[str, str | None]] = field(default_factory=list)
    drop_after: dict[str, int] = field(default_factory=dict)
    ignore_range: bool = False
    lock: threading.Lock = field(default_factory=threading.Lock)


def _handler(state: ServerState) -> type[BaseHTTPRequestHandler]:
    class Handler(BaseHTTPRequestHandler):
        protocol_version = "HTTP/1.1"

        def log_message(self, format: str, *args: object) -> None:
            """Keep the test output quiet."""

        def do_GET(self) -> None:
            url_path = self.path.split("?")[0]
            range_header = self.headers.get("Range")
            with state.lock:
                state.requests.append((url_path, range_header))
                drop = state.drop_after.pop(url_path, None)
            file = state.root / url_path.lstrip("/")
            if ".." in url_path or not file.is_file():
                self.send_error(404, "Not Found")
                return
            data = file.read_bytes()
            start = 0
            if range_header and not state.ignore_range:
                start = int(range_header.removeprefix("bytes=").split("-")[0])
                if start >= len(data):
                    self.send_response(416, "Range Not Satisfiable")
                    self.send_header("Content-Range", f"bytes */{len(data)}")
                    self.send_header("Content-Length", "0")
                    self.end_headers()
                    return
                self.send_response(206, "Partial Content")
                self.send_header("Content-Range", f"bytes {start}-{len(data) - 1}/{len(data)}")
            else:
                self.send_response(200, "OK")
            body = data[start:]
            self.send_header("Content-Length", str(len(body)))
            self.send_header("Content-Type", "application/octet-stream")
            if drop is not None:
                self.send_header("Connection", "close")
            self.end_headers()
            if drop is not None:
                self.wfile.write(body[:drop])
                self.wfile.flush()
                self.close_connection = True
                return
            self.wfile.write(body)

    return Handler


@dataclass
class Mirror:
    url: str
    state: ServerState
    originals: dict[str, Path]

    def gets(self, name: str) -> list[str | None]:
        """The Range headers of the requests for files called ``name``."""
        return [r for p, r in self.state.requests if p.endswith("/" + name)]


@pytest.fixture
def mirror(data_dir: Path, tmp_path: Path) -> Iterator[Mirror]:
    """A CMU-layout server on 127.0.0.1 (port chosen by the OS) with trials 01_01, 11_01."""
    root = tmp_path / "server"
    source = data_dir / "cmu" / "asfamc"
    originals = {}
    for subject, trial in (("01", "01_01"), ("11", "11_01")):
        folder = root / "subjects" / subject
        folder.mkdir(parents=True)
        for name in (f"{subject}.asf", f"{trial}.amc"):
            shutil.copyfile(source / name, folder / name)
            originals[name] = source / name
    shutil.copyfile(data_dir / "cmu" / INDEX_NAME, root / INDEX_NAME)
    state = ServerState(root)
    server = ThreadingHTTPServer(("127.0.0.1", 0), _handler(state))
    thread = threading.Thread(
        target=server.serve_forever, kwargs={"poll_interval": 0.05}, daemon=True
    )
    thread.start()
    try:
        yield Mirror(f"http://127.0.0.1:{server.server_address[1]}", state, originals)
    finally:
        server.shutdown()
        server.server_close()
        thread.join()


def _same_bytes(dest: Path, mirror: Mirror, name: str) -> bool:
    return (dest / name).read_bytes() == mirror.originals[name].read_bytes()


def test_cli_fetches_trials_with_labels(
    mirror: Mirror, tmp_path: Path, capsys: pytest.CaptureFixture
) -> None:
    dest = tmp_path / "cache"
    argv = ["data", "fetch", "cmu", "--trials", "1_1,11_01", "--dest", str(dest)]
    assert main([*argv, "--base-url", mirror.url + "/"]) == 0
    out = capsys.readouterr().out
    assert "fetched 4 files" in out
    for name in ("01.asf", "01_01.amc", "11.asf", "11_01.amc"):
        assert _same_bytes(dest, mirror, name)
    index = read_cmu_index()
    assert read_labels(dest / "labels.tsv") == {t: index[t] for t in ("01_01", "11_01")}
    assert not list(dest.glob("*.part"))
    assert not list(dest.glob(".*"))
    # A second run skips complete files without asking the server for them.
    before = len(mirror.state.requests)
    assert main([*argv, "--base-url", mirror.url]) == 0
    assert "4 already complete" in capsys.readouterr().out
    assert len(mirror.state.requests) == before


def test_subjects_and_all_use_the_index(mirror: Mirror, tmp_path: Path) -> None:
    dest = tmp_path / "by_subject"
    base = ["data", "fetch", "cmu", "--base-url", mirror.url, "--dest"]
    assert main([*base, str(dest), "--subjects", "11"]) == 0
    assert sorted(p.name for p in dest.iterdir()) == ["11.asf", "11_01.amc", "labels.tsv"]
    small_index = tmp_path / "index.txt"
    small_index.write_text("my mirror\n\n01_01\tjumps\n11_01\tkick\n")
    everything = tmp_path / "all"
    assert main([*base, str(everything), "--all", "--index", str(small_index)]) == 0
    assert read_labels(everything / "labels.tsv") == {"01_01": "jumps", "11_01": "kick"}
    for name in ("01.asf", "01_01.amc", "11.asf", "11_01.amc"):
        assert _same_bytes(everything, mirror, name)


def test_interrupted_download_resumes_with_a_range_request(mirror: Mirror, tmp_path: Path) -> None:
    dest = tmp_path / "resume"
    cut = 500_000
    mirror.state.drop_after["/subjects/01/01_01.amc"] = cut
    index = read_cmu_index()
    with pytest.raises(DataError, match="interrupted") as info:
        fetch_cmu(["01_01"], dest, index, base_url=mirror.url, retries=0, progress=False)
    assert not isinstance(info.value, HttpStatusError)
    # Nothing half-written under the final name; the bytes so far are in the .part.
    assert not (dest / "01_01.amc").exists()
    part = part_path(dest / "01_01.amc")
    assert part.stat().st_size == cut
    assert part.read_bytes() == mirror.originals["01_01.amc"].read_bytes()[:cut]
    assert "01_01" not in (
        read_labels(dest / "labels.tsv") if (dest / "labels.tsv").exists() else {}
    )
    result = fetch_cmu(["01_01"], dest, index, base_url=mirror.url, retries=0, progress=False)
    assert mirror.gets("01_01.amc") == [None, f"bytes={cut}-"]
    assert _same_bytes(dest, mirror, "01_01.amc")
    assert not part.exists()
    assert dest / "01_01.amc" in result.fetched
    assert dest / "01.asf" in result.skipped
    size = mirror.originals["01_01.amc"].stat().st_size
    assert result.bytes_received == size - cut
    assert read_labels(dest / "labels.tsv") == {"01_01": index["01_01"]}


def test_a_dropped_connection_is_resumed_within_one_run(mirror: Mirror, tmp_path: Path) -> None:
    mirror.state.drop_after["/subjects/11/11_01.amc"] = 123_457
    target = tmp_path / "one" / "11_01.amc"
    seen: list[tuple[int, int | None]] = []
    final_name_used: list[bool] = []

    def on_progress(done: int, total: int | None) -> None:
        seen.append((done, total))
        final_name_used.append(target.exists())

    received = download(
        mirror.url + "/subjects/11/11_01.amc", target, retries=1, on_progress=on_progress
    )
    assert len(final_name_used) > 2
    assert not any(final_name_used)
    assert target.read_bytes() == mirror.originals["11_01.amc"].read_bytes()
    assert received == target.stat().st_size
    assert mirror.gets("11_01.amc") == [None, "bytes=123457-"]
    assert seen[-1] == (target.stat().st_size, target.stat().st_size)
    assert all(a[0] <= b[0] for a, b in itertools.pairwise(seen))


def test_complete_part_and_server_ignoring_ranges(mirror: Mirror, tmp_path: Path) -> None:
    original = mirror.originals["01.asf"].read_bytes()
    # A .part holding the whole file: the server answers 416 and the part is renamed.
    target = tmp_path / "a" / "01.asf"
    target.parent.mkdir()
    part_path(target).write_bytes(original)
    download(mirror.url + "/subjects/01/01.asf", target)
    assert target.read_bytes() == original
    assert mirror.gets("01.asf") == [f"bytes={len(original)}-"]
    # A server that ignores Range sends the whole file (200): it replaces the part.
    mirror.state.ignore_range = True
    other = tmp_path / "b" / "01.asf"
    other.parent.mkdir()
    part_path(other).write_bytes(b"garbage that is not the start of the file")
    download(mirror.url + "/subjects/01/01.asf", other)
    assert other.read_bytes() == original


def test_missing_trial_is_one_line_exit_2_and_others_still_fetched(
    mirror: Mirror, tmp_path: Path, capsys: pytest.CaptureFixture
) -> None:
    dest = tmp_path / "missing"
    code = main(
        ["data", "fetch", "cmu", "--trials", "01_02,01_01", "--dest", str(dest)]
        + ["--base-url", mirror.url]
    )
    err = capsys.readouterr().err
    assert code == 2
    assert err.count("\n") == 1
    assert "1 of 3 files failed" in err
    assert "01_02.amc: HTTP 404" in err
    assert "Traceback" not in err
    assert not (dest / "01_02.amc").exists()
    assert not part_path(dest / "01_02.amc").exists()
    assert _same_bytes(dest, mirror, "01_01.amc")
    assert set(read_labels(dest / "labels.tsv")) == {"01_01"}
    with pytest.raises(HttpStatusError) as info:
        download(mirror.url + "/subjects/01/01_02.amc", dest / "x.amc")
    assert info.value.status == 404


def test_connection_refused_is_one_line_exit_2(
    tmp_path: Path, capsys: pytest.CaptureFixture
) -> None:
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        port = probe.getsockname()[1]
    dest = tmp_path / "refused"
    code = main(
        ["data", "fetch", "cmu", "--trials", "01_01", "--dest", str(dest)]
        + ["--base-url", f"http://127.0.0.1:{port}"]
    )
    err = capsys.readouterr().err
    assert code == 2
    assert err.count("\n") == 1
    assert err.startswith("cannot connect to http://127.0.0.1:")
    assert not (dest / "01.asf").exists()


@pytest.mark.parametrize(
    ("option", "value", "words"),
    [
        ("--trials", "1-1", "expected a trial id like 02_01"),
        ("--trials", ",", "at least one trial"),
        ("--subjects", "two", "expected subject numbers"),
        ("--subjects", "4", "subject 4 has no trials"),
        ("--base-url", "ftp://x", "http:// or https://"),
    ],
)
def test_bad_options_are_one_line_exit_2(
    tmp_path: Path, capsys: pytest.CaptureFixture, option: str, value: str, words: str
) -> None:
    argv = ["data", "fetch", "cmu", "--dest", str(tmp_path / "d"), option, value]
    if option == "--base-url":
        argv += ["--trials", "01_01"]
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1
    assert words in err
    assert not (tmp_path / "d").exists() or not any((tmp_path / "d").iterdir())


def test_index_is_downloaded_when_not_available_locally(mirror: Mirror, tmp_path: Path) -> None:
    empty_data = tmp_path / "no_data"
    empty_data.mkdir()
    dest = tmp_path / "dl"
    argv = ["--data", str(empty_data), "data", "fetch", "cmu", "--subjects", "11"]
    assert main([*argv, "--dest", str(dest), "--base-url", mirror.url]) == 0
    assert (dest / INDEX_NAME).read_bytes() == (mirror.state.root / INDEX_NAME).read_bytes()
    assert mirror.gets(INDEX_NAME) == [None]
    assert read_labels(dest / "labels.tsv") == {"11_01": read_cmu_index()["11_01"]}


def test_plan_puts_each_subject_skeleton_first(tmp_path: Path) -> None:
    plan = plan_downloads(["10_01", "2_1", "10_02", "10_01"], tmp_path, "http://h/")
    assert [d.url for d in plan] == [
        "http://h/subjects/10/10.asf",
        "http://h/subjects/02/02.asf",
        "http://h/subjects/10/10_01.amc",
        "http://h/subjects/02/02_01.amc",
        "http://h/subjects/10/10_02.amc",
    ]
    assert [d.path.name for d in plan][:2] == ["10.asf", "02.asf"]
