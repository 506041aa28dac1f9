"""docker/: the Dockerfile, compose.yaml and the lock files, checked without a docker engine.

Docker cannot run in CI, so the files are checked against what they name: every `flutterwatch`
command line in compose parses with the real CLI parser (a missing command or flag FAILS), every
endpoint is a listen endpoint of the router's mounted zenoh configuration, every path exists in
the image, volumes and depends_on are consistent, the base image is pinned, the user is not
root, and the requirements lock pins a closed set that satisfies pyproject.toml.
"""

from __future__ import annotations

import argparse
import fnmatch
import importlib
import json
import re
import shlex
import shutil
import subprocess
import tomllib
from importlib.metadata import PackageNotFoundError, distribution
from pathlib import Path

import pytest
import yaml
from packaging.requirements import Requirement
from packaging.utils import canonicalize_name
from packaging.version import Version

from tests.deploy import zenoh_configs as zc

ROOT = zc.ROOT
DOCKER = zc.DOCKER
COMPOSE = DOCKER / "compose.yaml"
DOCKERFILE = DOCKER / "Dockerfile"
PYPROJECT = tomllib.loads((ROOT / "pyproject.toml").read_text())
import flutterwatch  # noqa: E402

FLUTTERWATCH_IMAGE = (
    f"flutterwatch:{flutterwatch.__version__}"  # the image is tagged with the version
)
# the image's target platform, for dependency markers
MARKER_ENV = {
    "python_version": "3.11",
    "python_full_version": "3.11.7",
    "sys_platform": "linux",
    "platform_system": "Linux",
    "platform_machine": "x86_64",
    "os_name": "posix",
    "implementation_name": "cpython",
    "platform_python_implementation": "CPython",
    "extra": "",
}


# --------------------------------------------------------------------------- parsers


def dockerfile_instructions(path: Path = DOCKERFILE) -> list[tuple[str, str]]:
    """(INSTRUCTION, arguments) in order; comments dropped, continuation lines joined."""
    out: list[tuple[str, str]] = []
    pending = ""
    for raw in path.read_text().splitlines():
        line = raw.strip()
        if not pending and (not line or line.startswith("#")):
            continue
        if pending and line.startswith("#"):
            continue
        if line.endswith("\\"):
            pending += line[:-1] + " "
            continue
        line = pending + line
        pending = ""
        word, _, rest = line.partition(" ")
        out.append((word.upper(), rest.strip()))
    assert not pending, "Dockerfile ends inside a continuation line"
    return out


def final_stage(instr: list[tuple[str, str]]) -> list[tuple[str, str]]:
    last_from = max(i for i, (w, _) in enumerate(instr) if w == "FROM")
    return instr[last_from:]


def exec_form(args: str) -> list[str]:
    value = json.loads(args)
    assert isinstance(value, list) and all(isinstance(v, str) for v in value), args
    return value


def global_args(instr: list[tuple[str, str]]) -> dict[str, str]:
    """ARG defaults declared before the first FROM (the ones FROM may use)."""
    out = {}
    for word, rest in instr:
        if word == "FROM":
            break
        if word == "ARG" and "=" in rest:
            k, v = rest.split("=", 1)
            out[k.strip()] = v.strip().strip('"')
    return out


def base_images(instr: list[tuple[str, str]]) -> list[str]:
    args = global_args(instr)
    bases = []
    for word, rest in instr:
        if word == "FROM":
            image = rest.split()[0]
            image = re.sub(r"\$\{?(\w+)\}?", lambda m: args[m.group(1)], image)
            bases.append(image)
    return bases


def copies(instr: list[tuple[str, str]]) -> list[tuple[list[str], str]]:
    """(sources, destination) of every COPY from the build context (not --from=stage)."""
    out = []
    for word, rest in instr:
        if word != "COPY":
            continue
        parts = shlex.split(rest)
        if any(p.startswith("--from") for p in parts):
            continue
        parts = [p for p in parts if not p.startswith("--")]
        out.append((parts[:-1], parts[-1]))
    return out


def compose() -> dict:
    return yaml.safe_load(COMPOSE.read_text())


def interpolate(arg: str, env: dict[str, str]) -> str:
    """compose's ``${VAR:-default}`` / ``${VAR}`` interpolation."""

    def sub(m: re.Match) -> str:
        name, default = m.group(1), m.group(3)
        if name in env and (env[name] or default is None):
            return env[name]
        assert default is not None, f"${{{name}}} has no default in compose.yaml"
        return default

    return re.sub(r"\$\{(\w+)(:-(.*?))?\}", sub, arg)


def variables(doc: dict) -> set[str]:
    return set(re.findall(r"\$\{(\w+)", COMPOSE.read_text())) if doc else set()


def flutterwatch_services(doc: dict) -> dict[str, dict]:
    """Services that run the flutterwatch image with its own entrypoint."""
    return {
        n: s
        for n, s in doc["services"].items()
        if s.get("image") == FLUTTERWATCH_IMAGE and "entrypoint" not in s
    }


def command_variants(doc: dict, service: dict) -> list[list[str]]:
    """The command with every variable at its default, and with the documented viewer sink."""
    cmd = service["command"]
    assert isinstance(cmd, list), "commands are written in exec (list) form"
    env_sets: list[dict[str, str]] = [{}]
    if any("FLUTTERWATCH_RERUN" in a for a in cmd):
        env_sets.append({"FLUTTERWATCH_RERUN": doc["x-flutterwatch"]["viewer_sink"]})
    return [[interpolate(a, env) for a in cmd] for env in env_sets]


def cli_parse(argv: list[str]) -> argparse.Namespace:
    """Parse ``flutterwatch ARGV`` exactly as flutterwatch.cli.main does, without running it."""
    from flutterwatch import cli

    name = argv[0]
    if name not in cli.COMMANDS:
        pytest.fail(
            f"compose runs `flutterwatch {name}`, but flutterwatch/cli.py COMMANDS has no "
            f"{name!r} (have {sorted(cli.COMMANDS)}): add flutterwatch/commands/{name}.py"
        )
    try:
        module = importlib.import_module(f"flutterwatch.commands.{name}")
    except ModuleNotFoundError as exc:
        pytest.fail(f"`flutterwatch {name}` is registered but its module does not import: {exc}")
    parser = cli._parser()
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    module.add_arguments(sub.choices[name])
    try:
        return parser.parse_args(argv)
    except SystemExit:
        pytest.fail(
            f"`flutterwatch {shlex.join(argv)}` does not parse with the real CLI "
            "(argparse's message above names the flag)"
        )


def endpoints_in(args: list[str]) -> list[str]:
    return [a for a in args if re.fullmatch(r"(tcp|tls|udp|quic|ws)/[^/]+:\d+", a)]


def all_command_lines(doc: dict) -> list[tuple[str, list[str]]]:
    """(service, argv) of every command and test line in compose (interpolated)."""
    out = []
    for name, svc in doc["services"].items():
        for key in ("command", "entrypoint"):
            if isinstance(svc.get(key), list):
                out.append((name, [interpolate(a, {}) for a in svc[key]]))
        if "healthcheck" in svc:
            out.append((name, svc["healthcheck"]["test"]))
    return out


# --------------------------------------------------------------------------- Dockerfile


def test_dockerfile_parses_into_known_instructions():
    instr = dockerfile_instructions()
    known = {
        "FROM",
        "ARG",
        "ENV",
        "RUN",
        "COPY",
        "WORKDIR",
        "USER",
        "VOLUME",
        "ENTRYPOINT",
        "CMD",
        "LABEL",
        "HEALTHCHECK",
        "EXPOSE",
    }
    assert {w for w, _ in instr} <= known
    assert instr[0][0] in ("ARG", "FROM")
    assert sum(w == "FROM" for w, _ in instr) == 2  # build stage + runtime stage


def test_base_image_is_slim_python_311_pinned_by_full_tag():
    bases = base_images(dockerfile_instructions())
    for image in bases:
        # a full x.y.z tag (never latest, never a moving 3.11), optionally with a digest
        m = re.fullmatch(r"python:(3)\.(11)\.(\d+)-slim(-[a-z]+)?(@sha256:[0-9a-f]{64})?", image)
        assert m, f"base image {image!r} must be python:3.11.<patch>-slim[-<debian>] pinned"
    assert len(set(bases)) == 1, "build and runtime stages share one base"


def test_runs_as_a_non_root_user_created_in_the_image():
    stage = final_stage(dockerfile_instructions())
    users = [rest for w, rest in stage if w == "USER"]
    assert users, "the runtime stage sets USER"
    user = users[-1].split(":")[0]
    assert user not in ("root", "0") and not user.startswith("0")
    created = " ".join(rest for w, rest in stage if w == "RUN")
    assert re.search(rf"useradd\b[^&]*\b{re.escape(user)}\b", created), f"{user} is created"
    uid = re.search(r"--uid\s+(\d+)", created)
    assert uid and int(uid.group(1)) >= 1000, "a fixed unprivileged uid"
    words = [w for w, _ in stage]
    assert max(i for i, w in enumerate(words) if w == "USER") < words.index("ENTRYPOINT")


def test_entrypoint_is_the_flutterwatch_console_script():
    stage = final_stage(dockerfile_instructions())
    entry = [exec_form(rest) for w, rest in stage if w == "ENTRYPOINT"]
    assert entry == [["flutterwatch"]]
    assert PYPROJECT["project"]["scripts"]["flutterwatch"] == "flutterwatch.cli:main"


def test_sessions_volume_is_data_and_owned_by_the_service_user():
    stage = final_stage(dockerfile_instructions())
    vols = [exec_form(rest) for w, rest in stage if w == "VOLUME"]
    assert vols == [["/data"]]
    words = [w for w, _ in stage]
    user = [rest for w, rest in stage if w == "USER"][-1]
    chown = [
        i
        for i, (w, rest) in enumerate(stage)
        if w == "RUN" and re.search(rf"chown\s+{user}(:{user})?\s+/data\b", rest)
    ]
    assert chown and chown[0] < words.index("VOLUME"), "chown /data before VOLUME"


def test_dependencies_installed_exactly_from_the_lock_then_checked():
    runs = [rest for w, rest in final_stage(dockerfile_instructions()) if w == "RUN"]
    pip = [r for r in runs if "pip install" in r]
    assert any(re.search(r"pip install --no-deps -r \S*requirements\.lock", r) for r in pip)
    assert any("pip check" in r for r in pip), "pip check proves the lock is complete"
    assert all("--no-deps" in r for r in pip), "no resolver in the runtime stage"
    build = [rest for w, rest in dockerfile_instructions() if w == "RUN"]
    assert any("--no-build-isolation" in r for r in build), "build backend from the pinned lock"


def test_no_secret_and_nothing_from_shared_goes_into_the_image():
    instr = dockerfile_instructions()
    for w, rest in instr:
        if w in ("ENV", "ARG"):
            assert not re.search(
                r"(PASSWORD|SECRET|TOKEN|PRIVATE|_KEY)\w*\s*=", rest, re.IGNORECASE
            ), rest
    for sources, _dest in copies(instr):
        for s in sources:
            assert not s.startswith(("..", "/")), f"COPY {s} leaves the build context"
            assert "shared" not in Path(s).parts
            assert not re.search(r"\.(pem|key|crt|p12)$|tls", s), (
                f"COPY {s}: certificates and keys are mounted at run time, never baked in"
            )


def _ignored(rel: str, patterns: list[str]) -> bool:
    """.dockerignore semantics, simplified: last matching pattern wins; '!' re-includes; a
    pattern naming a directory covers everything below it."""
    ignored = False
    for pat in patterns:
        neg = pat.startswith("!")
        p = pat[1:] if neg else pat
        p = p.rstrip("/")
        if p.startswith("**/"):
            hit = any(fnmatch.fnmatch(part, p[3:]) for part in rel.split("/"))
        else:
            hit = fnmatch.fnmatch(rel, p) or rel.startswith(p + "/")
        if hit:
            ignored = not neg
    return ignored


def test_every_copied_path_exists_and_passes_the_dockerignore():
    ignore = DOCKER / "Dockerfile.dockerignore"
    patterns = [
        ln.strip()
        for ln in ignore.read_text().splitlines()
        if ln.strip() and not ln.strip().startswith("#")
    ]
    assert _ignored(".venv/bin/python", patterns), "the venv never enters the build context"
    assert _ignored("predictor/__pycache__/x.pyc", patterns)
    for sources, _dest in copies(dockerfile_instructions()):
        for s in sources:
            path = ROOT / s
            assert path.exists(), f"COPY {s}: not in the repository"
            files = [path] if path.is_file() else [p for p in path.rglob("*.py")]
            assert files, s
            for f in files:
                rel = f.relative_to(ROOT).as_posix()
                assert not _ignored(rel, patterns), f"COPY {s}: {rel} is excluded by {ignore.name}"
    # the package's runtime data (protobuf schemas) is inside a copied package
    folders = PYPROJECT["tool"]["setuptools"]["package-dir"]
    for package, patterns in PYPROJECT["tool"]["setuptools"]["package-data"].items():
        folder = ROOT / folders[package.rsplit(".", 1)[0] if package not in folders else package]
        if package not in folders:  # a subpackage: its folder under its parent's
            folder = folder / package.rsplit(".", 1)[1]
        for pattern in patterns:
            assert list(folder.glob(pattern)), (package, pattern)


def image_path(container_path: str) -> Path:
    """The repository file that the Dockerfile COPYs to ``container_path``."""
    for sources, dest in copies(final_stage(dockerfile_instructions())):
        if len(sources) == 1 and dest == container_path:
            return ROOT / sources[0]
        if dest.endswith("/") and container_path.startswith(dest):
            return ROOT / sources[0] / container_path[len(dest) :]
    raise AssertionError(f"{container_path} is not COPYed into the image")


# --------------------------------------------------------------------------- lock files


def read_lock(path: Path) -> dict[str, Version]:
    out: dict[str, Version] = {}
    for raw in path.read_text().splitlines():
        line = raw.split("#", 1)[0].strip()
        if not line:
            continue
        m = re.fullmatch(r"([A-Za-z0-9_.\-]+)==([0-9][A-Za-z0-9.+!\-]*)", line)
        assert m, f"{path.name}: {line!r} is not an exact NAME==VERSION pin"
        name = canonicalize_name(m.group(1))
        assert name not in out, f"{path.name}: {name} pinned twice"
        out[name] = Version(m.group(2))
    return out


def test_lock_pins_every_runtime_dependency_within_its_range():
    lock = read_lock(DOCKER / "requirements.lock")
    for spec in PYPROJECT["project"]["dependencies"]:
        req = Requirement(spec)
        name = canonicalize_name(req.name)
        assert name in lock, f"pyproject dependency {req.name} is not in requirements.lock"
        assert req.specifier.contains(lock[name], prereleases=True), (
            f"lock pins {name}=={lock[name]}, outside pyproject's {req.specifier}"
        )
    assert canonicalize_name(PYPROJECT["project"]["name"]) not in lock  # installed from the wheel


def test_lock_is_closed_under_the_dependencies_of_what_it_pins():
    lock = read_lock(DOCKER / "requirements.lock")
    checked = 0
    for name, version in lock.items():
        try:
            dist = distribution(name)
        except PackageNotFoundError:
            pytest.fail(
                f"{name} is locked but not installed in the test venv: regenerate the "
                "lock from the venv (docs/deploy.md)"
            )
        for spec in dist.requires or []:
            req = Requirement(spec)
            if req.marker is not None and not req.marker.evaluate(MARKER_ENV):
                continue
            dep = canonicalize_name(req.name)
            assert dep in lock, f"{name} requires {req}, which requirements.lock lacks"
            assert req.specifier.contains(lock[dep], prereleases=True), (
                f"{name} requires {req}; the lock pins {dep}=={lock[dep]}"
            )
            checked += 1
        if Version(dist.version) != version:
            # the venv moved on: the lock still has to be closed, but say which pins are old
            print(f"note: lock pins {name}=={version}, venv has {dist.version}")
    assert checked > 10  # the closure check looked at real requirement lists
    # nothing superfluous: every pin is reachable from pyproject's dependencies
    reach, todo = set(), [Requirement(s) for s in PYPROJECT["project"]["dependencies"]]
    while todo:
        req = todo.pop()
        name = canonicalize_name(req.name)
        if name in reach or (req.marker is not None and not req.marker.evaluate(MARKER_ENV)):
            continue
        reach.add(name)
        todo += [Requirement(s) for s in distribution(name).requires or []]
    assert set(lock) == reach, f"not needed: {sorted(set(lock) - reach)}"


def test_build_lock_pins_a_backend_that_pyproject_accepts():
    lock = read_lock(DOCKER / "build-requirements.lock")
    for spec in PYPROJECT["build-system"]["requires"]:
        req = Requirement(spec)
        name = canonicalize_name(req.name)
        assert name in lock and req.specifier.contains(lock[name])


# --------------------------------------------------------------------------- compose


def test_compose_uses_only_the_declared_variables_and_extension_fields():
    doc = compose()
    assert variables(doc) == {"FLUTTERWATCH_RERUN"}
    sinks = doc["x-flutterwatch"]
    cmd = doc["services"]["monitor"]["command"]
    assert interpolate(cmd[-1], {}) == sinks["rrd_sink"]


def test_router_is_eclipse_zenoh_1x_matching_the_python_wheel_with_its_config_mounted():
    doc = compose()
    router = doc["services"]["router"]
    m = re.fullmatch(r"eclipse/zenoh:(\d+)\.(\d+)\.(\d+)", router["image"])
    assert m, "router image pinned to an x.y.z tag"
    wheel = Version(distribution("eclipse-zenoh").version)
    assert (int(m.group(1)), int(m.group(2))) == (wheel.major, wheel.minor) == (1, 10)
    cmd = router["command"]
    assert cmd[0] in ("-c", "--config")
    mounts = dict(reversed(v.split(":")[:2]) for v in router["volumes"])
    assert cmd[1] in mounts, "the -c file is a mounted path"
    host_file = (COMPOSE.parent / mounts[cmd[1]]).resolve()
    assert host_file == (DOCKER / "zenoh" / "router.json5").resolve()
    assert all(v.endswith(":ro") for v in router["volumes"]), "configs are mounted read-only"
    conf = zc.load("router.json5")
    assert zc.get(conf, "mode") == "router"
    ports = {p.split(":")[-1].split("/")[0] for p in router["ports"]}
    listen_ports = {e.rsplit(":", 1)[1] for e in zc.get(conf, "listen/endpoints")}
    assert listen_ports <= ports, "the router's listen port is published"
    # plain TCP without access control: published on the host's loopback only (issue 13)
    assert all(p.startswith("127.0.0.1:") for p in router["ports"]), router["ports"]


def test_every_flutterwatch_command_parses_with_the_real_cli():
    doc = compose()
    services = flutterwatch_services(doc)
    assert set(services) == {"predict", "monitor", "source"}
    for svc in services.values():
        for argv in command_variants(doc, svc):
            cli_parse(argv)


def test_commands_name_the_roles_they_play():
    doc = compose()
    svc = doc["services"]
    predict = cli_parse(svc["predict"]["command"])
    monitor = cli_parse(command_variants(doc, svc["monitor"])[0])
    viewer_monitor = cli_parse(command_variants(doc, svc["monitor"])[1])
    source = cli_parse(svc["source"]["command"])
    assert (predict.command, monitor.command, source.command) == ("predict", "monitor", "simulate")
    assert monitor.loci == predict.out == "/data/loci.json"
    assert monitor.connect == source.connect == "tcp/router:7447"
    assert getattr(monitor, "listen", None) is None and getattr(source, "listen", None) is None
    assert monitor.aircraft == source.aircraft == "bah"
    # every run (a crash-restart, the next `compose up`) records into a new folder: a recorded
    # flight is never overwritten (the monitor refuses existing files; no --overwrite here)
    assert monitor.session_dir == "/data/sessions" and not monitor.overwrite
    assert (monitor.mcap, monitor.rrd, monitor.report) == (
        "session.mcap",
        "session.rrd",
        "report.json",
    )
    assert not any(Path(p).is_absolute() for p in (monitor.mcap, monitor.rrd, monitor.report))
    assert predict.overwrite, "the loci are recomputed from the model at every `compose up`"
    assert getattr(monitor, "viewer", None) is None
    assert viewer_monitor.viewer == "rerun+http://viewer:9876/proxy"
    assert getattr(viewer_monitor, "rrd", None) is None
    assert float(source.rate) == 512 and float(source.speedup) >= 1
    assert getattr(source, "mcap", None) is None, "the source publishes; the monitor records"


def test_endpoints_are_router_listen_endpoints():
    doc = compose()
    conf = zc.load("router.json5")
    listen = zc.get(conf, "listen/endpoints")
    named = [(svc, ep) for svc, argv in all_command_lines(doc) for ep in endpoints_in(argv)]
    assert {svc for svc, _ in named} >= {"monitor", "source"}
    for svc, ep in named:
        proto, rest = ep.split("/", 1)
        host, port = rest.rsplit(":", 1)
        assert host in doc["services"], f"{svc}: {ep} names no compose service"
        assert any(
            lp == proto and lh in ("0.0.0.0", "[::]", host) and lport == port
            for lp, lh, lport in (re.match(r"(\w+)/(.+):(\d+)$", e).groups() for e in listen)
        ), f"{svc}: {ep} matches no router listen endpoint {listen}"
        assert svc == host or host in doc["services"][svc].get("depends_on", {}), (
            f"{svc} connects to {host} without depending on it"
        )


def test_monitor_healthcheck_queries_its_own_status_key_through_the_router():
    from flutterwatch.service import wire

    doc = compose()
    monitor = doc["services"]["monitor"]
    test = monitor["healthcheck"]["test"]
    assert test[:3] == ["CMD", "python", "/app/docker/healthcheck.py"]
    assert image_path(test[2]) == DOCKER / "healthcheck.py"
    args = dict(zip(test[3::2], test[4::2]))
    parsed = cli_parse(command_variants(doc, monitor)[0])
    assert args["--connect"] == parsed.connect
    assert args["--key"] == wire.Keys(aircraft=parsed.aircraft).status
    assert doc["services"]["source"]["depends_on"]["monitor"]["condition"] == "service_healthy"


def test_depends_on_and_volumes_are_consistent():
    doc = compose()
    services = doc["services"]
    declared = set(doc.get("volumes", {}))
    for name, svc in services.items():
        for dep, spec in svc.get("depends_on", {}).items():
            assert dep in services, f"{name} depends on unknown {dep}"
            assert spec["condition"] in (
                "service_started",
                "service_healthy",
                "service_completed_successfully",
            )
            if spec["condition"] == "service_healthy":
                assert "healthcheck" in services[dep], f"{dep} has no healthcheck"
        for vol in svc.get("volumes", []):
            source, target = vol.split(":")[:2]
            if source.startswith((".", "/")):
                assert (COMPOSE.parent / source).exists(), f"{name}: bind source {source} missing"
            else:
                assert source in declared, f"{name}: volume {source} not declared"
            if target == "/data":
                assert source == "sessions"
        for net in svc.get("networks", []):
            assert net in doc["networks"]
    assert declared == {"sessions"}
    # the loci the monitor reads are written first, by a one-shot on the same volume
    mon = services["monitor"]["depends_on"]
    assert mon["predict"]["condition"] == "service_completed_successfully"
    assert services["predict"]["restart"] == "no"

    # no cycles
    def visit(n, path):
        assert n not in path, f"depends_on cycle {path + [n]}"
        for d in services[n].get("depends_on", {}):
            visit(d, path + [n])

    for n in services:
        visit(n, [])
    # every flutterwatch role shares the sessions volume and the router's network
    for name, svc in flutterwatch_services(doc).items():
        assert "sessions:/data" in svc["volumes"], name
        assert set(svc["networks"]) == set(services["router"]["networks"])


def test_image_inputs_exist_and_the_demo_flies_toward_the_predicted_flutter_speed(tmp_path):
    from flutterwatch import cli
    from flutterwatch.predictor.locifile import read_loci
    from flutterwatch.predictor.model import load_model
    from flutterwatch.simulator.schedule import schedule_from_dict

    doc = compose()
    svc = doc["services"]
    predict = svc["predict"]["command"]
    source = cli_parse(svc["source"]["command"])
    model_file = image_path(source.model)
    assert model_file == ROOT / "models" / "bah_wing.json"
    assert image_path(predict[1]) == model_file
    shared = ROOT.parent / "shared" / "data" / "bah_wing.json"
    if shared.exists():  # the committed copy is the shared data file, unchanged
        assert model_file.read_bytes() == shared.read_bytes()
    model = load_model(model_file)
    schedule = schedule_from_dict(json.loads(image_path(source.schedule).read_text()))
    sensors = source.sensors if isinstance(source.sensors, str) else ",".join(source.sensors)
    assert set(sensors.split(",")) <= set(model.labels)
    for p in schedule.points:
        for e in p.exciters:
            assert set(e.at) <= set(model.labels)

    # run the compose predict command itself (container paths mapped to the repository)
    argv = [str(model_file) if a == predict[1] else a for a in predict]
    argv[argv.index("--out") + 1] = str(tmp_path / "loci.json")
    assert cli.main(argv) == 0
    loci = read_loci(tmp_path / "loci.json")
    assert loci.flutter, "the BAH wing flutters within the predicted speed range"
    v_f = min(float(f["speed"]) for f in loci.flutter)  # loci file: {"mode", "speed", ...}
    speeds = [p.airspeed for p in schedule.points]
    assert speeds == sorted(speeds), "test points in increasing airspeed"
    assert min(loci.speeds) <= speeds[0] and speeds[-1] <= max(loci.speeds)
    # toward flutter but never through it: the last point within 10 % below the prediction
    assert speeds[-1] < v_f and speeds[-1] >= 0.9 * v_f, (speeds, v_f)


def test_viewer_profile_runs_rerun_with_flags_it_has():
    doc = compose()
    viewer = doc["services"]["viewer"]
    assert viewer["profiles"] == ["viewer"]
    assert viewer["entrypoint"] == ["rerun"]
    flags = [a for a in viewer["command"] if a.startswith("--")]
    exe = shutil.which("rerun", path=str(Path(importlib.import_module("sys").executable).parent))
    assert exe, "the rerun binary ships with rerun-sdk"
    env = {
        "HOME": "/nonexistent",
        "XDG_CONFIG_HOME": "/tmp",
        "XDG_DATA_HOME": "/tmp",
        "PATH": "/usr/bin:/bin",
    }
    help_text = subprocess.run(
        [exe, "--help"], capture_output=True, text=True, timeout=60, env=env, check=True
    ).stdout
    for f in flags:
        assert re.search(rf"^\s+{re.escape(f)}\b", help_text, re.MULTILINE), f"rerun has no {f}"
    cmd = viewer["command"]
    port = cmd[cmd.index("--port") + 1]
    sink = doc["x-flutterwatch"]["viewer_sink"]
    assert sink == f"--viewer=rerun+http://viewer:{port}/proxy"
    assert all(p.startswith("127.0.0.1:") for p in viewer["ports"]), "viewer not on every interface"
