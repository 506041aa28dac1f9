"""``flutterwatch screenshot``: a PNG of a recording in rerun's native viewer, without a display.

Starts the viewer binary shipped in the rerun-sdk wheel headless (``--headless``), bound to
127.0.0.1 on a free port, drives it with ``rerun.experimental.ViewerClient``: open the ``.rrd``
wait until everything is loaded, optionally select a
tab, a timeline and place the time cursor, let the views settle, save the screenshot, stop the viewer.
(``rerun --headless --screenshot-to`` alone takes the picture after a fixed number of frames,
before a large recording or a tabbed layout has finished loading: empty plots.)

Needs a Vulkan driver; without a GPU, Mesa's CPU one: ``apt-get install -y mesa-vulkan-drivers``.
The viewer's configuration, cache and analytics go to a temporary directory.
"""

from __future__ import annotations

import argparse
import os
import shutil
import socket
import subprocess
import tempfile
import time
from pathlib import Path

import numpy as np

from flutterwatch.commands._common import add_overwrite_argument, check_outputs
from flutterwatch.service.errors import ConfigError


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("rrd", help="recording (.rrd)")
    parser.add_argument("out", help="PNG to write")
    parser.add_argument(
        "--tab", type=int, help="make this tab (0-based) of the first tab container active"
    )
    parser.add_argument(
        "--size", default="1400x900", help="window size WIDTHxHEIGHT in points (default 1400x900)"
    )
    parser.add_argument("--timeline", help="timeline to select, e.g. airspeed or time")
    parser.add_argument(
        "--at",
        type=float,
        help="put the time cursor here (sequence value or seconds; default: the end)",
    )
    parser.add_argument(
        "--settle",
        type=float,
        default=3.0,
        help="seconds to let the views render after loading (default 3)",
    )
    parser.add_argument(
        "--scale",
        type=float,
        default=1.0,
        help="resize the PNG by this factor (the viewer renders at 2x; default 1)",
    )
    add_overwrite_argument(parser)


def run(args: argparse.Namespace) -> int:
    check_outputs([("OUT", args.out)], args.overwrite, make_parents={"OUT"})
    out = screenshot(
        args.rrd,
        args.out,
        tab=args.tab,
        size=args.size,
        timeline=args.timeline,
        at=args.at,
        settle_s=args.settle,
        scale=args.scale,
    )
    print(f"wrote {out}")
    return 0


def viewer_binary() -> Path:
    """The viewer executable inside the installed rerun-sdk wheel."""
    import rerun_cli

    path = Path(rerun_cli.__file__).parent / "rerun"
    if not os.access(path, os.X_OK):
        raise ConfigError(f"rerun viewer binary not found or not executable at {path}")
    return path


def _free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def screenshot(
    rrd: str,
    out: str,
    *,
    tab: int | None = None,
    size: str = "1400x900",
    timeline: str | None = None,
    at: float | None = None,
    settle_s: float = 3.0,
    scale: float = 1.0,
    timeout_s: float = 60.0,
) -> Path:
    """Render ``rrd`` in a headless viewer and save a PNG to ``out``; returns its path."""
    from rerun.experimental import ViewerClient

    rrd_p, out_p = Path(rrd).resolve(), Path(out).resolve()
    if not rrd_p.is_file():
        raise ConfigError(f"no such recording: {rrd}")
    w, _, h = size.partition("x")
    if not (w.isdigit() and h.isdigit() and int(w) >= 200 and int(h) >= 200):
        raise ConfigError(f"size = {size!r} must be WIDTHxHEIGHT, each >= 200")
    if not 0 < scale <= 1:
        raise ConfigError(f"scale = {scale} must be in (0, 1]")
    out_p.parent.mkdir(parents=True, exist_ok=True)

    tmp = tempfile.mkdtemp(prefix="fw-rerun-")
    env = dict(
        os.environ,
        HOME=tmp,
        XDG_CONFIG_HOME=f"{tmp}/config",
        XDG_CACHE_HOME=f"{tmp}/cache",
        XDG_DATA_HOME=f"{tmp}/data",
        XDG_RUNTIME_DIR=tmp,
        RUST_LOG="error",
    )
    binary = str(viewer_binary())
    subprocess.run(
        [binary, "analytics", "disable"], env=env, capture_output=True, timeout=30, check=False
    )
    port = _free_port()
    proc = subprocess.Popen(
        [
            binary,
            "--headless",
            "--bind",
            "127.0.0.1",
            "--port",
            str(port),
            "--window-size",
            size,
            "--hide-welcome-screen",
        ],
        env=env,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
    )
    try:
        client = _connect(ViewerClient, f"rerun+http://127.0.0.1:{port}/proxy", proc, timeout_s)
        client.open(str(rrd_p))
        deadline = time.monotonic() + timeout_s
        while client.get_state().loading:
            if time.monotonic() > deadline:
                raise ConfigError(f"the viewer did not finish loading {rrd} within {timeout_s:g} s")
            time.sleep(0.2)
        if tab is not None:
            _select_tab(client, tab)
        _seek(client, timeline, at)
        time.sleep(settle_s)
        _report_views(client)
        client.save_screenshot(str(out_p))
    finally:
        proc.terminate()
        try:
            proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
        shutil.rmtree(tmp, ignore_errors=True)
    if not out_p.is_file():
        raise ConfigError(f"the viewer did not write {out_p}")
    if scale < 1:
        from PIL import Image

        with Image.open(out_p) as im:
            im.convert("RGB").resize(
                (round(im.width * scale), round(im.height * scale)), Image.Resampling.LANCZOS
            ).save(out_p, optimize=True)
    return out_p


def _connect(client_cls, url: str, proc: subprocess.Popen, timeout_s: float):
    deadline = time.monotonic() + timeout_s
    while True:
        if proc.poll() is not None:
            err = proc.stderr.read().decode(errors="replace")[-2000:] if proc.stderr else ""
            raise ConfigError(
                f"the rerun viewer exited with code {proc.returncode} "
                f"(is mesa-vulkan-drivers installed?): {err.strip()}"
            )
        try:
            client = client_cls(url)
            client.get_state()
            return client
        except Exception:  # noqa: BLE001  (not up yet; any connection error means "retry")
            if time.monotonic() > deadline:
                raise ConfigError(
                    f"the rerun viewer did not answer at {url} within {timeout_s:g} s"
                ) from None
            time.sleep(0.2)


def _seek(client, timeline: str | None, at: float | None) -> None:
    """Select ``timeline`` and put the cursor at ``at`` (default: the timeline's last time)."""
    state = client.get_state()
    rec = next((r for r in state.recordings if r.store_id == state.active_recording), None)
    timelines = {tl.name: tl for tl in (rec.timelines if rec else [])}
    name = timeline or (rec.current_timeline if rec else None)
    tl = timelines.get(name) if name else None
    if tl is None:
        raise ConfigError(f"timeline {name!r} is not in the recording; it has {sorted(timelines)}")
    if at is None:
        if tl.end is None:
            client.set_time(name)
        elif tl.time_type == "sequence":
            client.set_time(name, sequence=int(tl.end))
        else:
            client.set_time(name, duration=np.timedelta64(int(tl.end), "ns"))
    elif tl.time_type == "sequence":
        client.set_time(name, sequence=round(at))
    else:
        client.set_time(name, duration=float(at))


def _select_tab(client, tab: int) -> None:
    """Make tab ``tab`` of the blueprint's first Tabs container the active one."""
    bp = client.get_blueprint()
    tabs = [
        (path, c)
        for path, parts in bp.blueprint.items()
        if (c := parts.get("ContainerBlueprint", {})).get("container_kind") == "Tabs"
    ]
    if not tabs:
        raise ConfigError("the recording's blueprint has no tab container")
    _, container = tabs[0]
    contents = container.get("contents", [])
    if not 0 <= tab < len(contents):
        raise ConfigError(f"tab = {tab} is outside [0, {len(contents) - 1}]")
    container["active_tab"] = contents[tab]
    client.set_blueprint(bp.blueprint, store_id=bp.store_id)


def _report_views(client) -> None:
    for view in client.get_state().views:
        for r in view.reports:
            print(f"view {view.name!r}: {r.severity}: {r.summary}")
