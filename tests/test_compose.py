"""docker-compose.yml / Dockerfile: parsed only (no Docker engine here). Every service's command
must be a real ``dess`` subcommand that the CLI parser accepts."""
from __future__ import annotations

import re
import shlex
from pathlib import Path

import pytest

yaml = pytest.importorskip("yaml")

from dess.cli import build_parser

REPO = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def compose():
    return yaml.safe_load((REPO / "docker-compose.yml").read_text())


def _cmd(service) -> list[str]:
    c = service["command"]
    return shlex.split(c) if isinstance(c, str) else [str(x) for x in c]


def test_services(compose):
    names = set(compose["services"])
    assert {"router", "plant", "recorder"} <= names
    assert {f"agent{i}" for i in range(1, 11)} <= names
    assert len(names) == 13


def test_every_command_is_a_dess_subcommand(compose):
    parser = build_parser()
    sub = next(a for a in parser._actions if a.__class__.__name__ == "_SubParsersAction")
    for name, svc in compose["services"].items():
        argv = _cmd(svc)
        assert argv[0] in sub.choices, (name, argv[0])
        args = parser.parse_args(argv)               # SystemExit(2) if an option is wrong
        assert callable(args.func), name


def test_wiring(compose):
    parser = build_parser()
    svcs = compose["services"]
    router = parser.parse_args(_cmd(svcs["router"]))
    assert router.command == "router"
    port = re.search(r":(\d+)$", router.listen[0])[1]
    runs, ids = set(), []
    for name, svc in svcs.items():
        a = parser.parse_args(_cmd(svc))
        assert svc["volumes"] == ["./logs:/app/logs", "./scenarios:/app/scenarios:ro"], name
        if name == "router":
            continue
        assert a.connect == [f"tcp/router:{port}"], name
        runs.add(a.run)
        assert "router" in svc.get("depends_on", []), name
        if a.command == "agent":
            ids.append(int(a.id))
    assert len(runs) == 1
    assert sorted(ids) == list(range(1, 11))
    plant = parser.parse_args(_cmd(svcs["plant"]))
    assert plant.wait_recorder


def test_scenario_in_one_place(compose):
    """The plant and every agent read the same scenario file, named once (x-scenario); the
    recorder has no scenario of its own: it takes the plant's over Zenoh (plant/config)."""
    from dess.commands.runtime import scenario_from_cli
    parser = build_parser()
    text = "\n".join(ln for ln in (REPO / "docker-compose.yml").read_text().splitlines()
                     if not ln.lstrip().startswith("#"))
    path = compose["x-scenario"]
    assert text.count(path) == 1                       # one place; aliases everywhere else
    files = {}
    for name, svc in compose["services"].items():
        a = parser.parse_args(_cmd(svc))
        if a.command in ("plant", "agent"):
            files[name] = a.scenario_file
            assert a.scenario is None, name            # no --scenario or options beside it
        if a.command == "record":
            assert a.metadata_json is None
    assert set(files) == {"plant"} | {f"agent{i}" for i in range(1, 11)}
    assert set(files.values()) == {path}
    # the file is in the mounted folder and is a valid scenario
    mount = compose["services"]["plant"]["volumes"][1].split(":")
    assert path.startswith(Path(mount[1]).name + "/") and mount[1] == "/app/" + path.split("/")[0]
    sc = scenario_from_cli(parser.parse_args(["simulate", "--scenario", str(REPO / path)]))
    assert sc.to_dict() == scenario_from_cli(parser.parse_args(
        ["plant", str(REPO / path), "--run", "x", "--connect", "tcp/a:1"])).to_dict()


def test_readme_says_how_to_run_compose_to_the_end():
    text = (REPO / "README.md").read_text()
    assert "docker compose up --build --exit-code-from plant" in text
    assert "scenarios/compose.toml" in text


def test_dockerfile_entrypoint_is_dess():
    text = (REPO / "Dockerfile").read_text()
    assert re.search(r'^ENTRYPOINT \["dess"\]', text, re.M)
    assert re.search(r"^ARG PYTHON_IMAGE=python:3\.11", text, re.M)
