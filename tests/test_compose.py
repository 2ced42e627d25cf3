"""docker-compose.yml / Dockerfile: parsed only (no Docker engine here). Every service's command
must be a real ``dess`` subcommand that the CLI parser accepts."""
from __future__ import annotations

import re
import shlex
from pathlib import Path

import pytest

yaml = pytest.importorskip("yaml")

from dess.cli import build_parser

from helpers import REPO


@pytest.fixture(scope="module")
def compose_all():
    return yaml.safe_load((REPO / "docker-compose.yml").read_text())


@pytest.fixture(scope="module")
def compose(compose_all):
    """The run's services (the cluster profile's: test_cluster_profile)."""
    return {**compose_all, "services": {k: v for k, v in compose_all["services"].items()
                                        if "cluster" not in v.get("profiles", [])}}


def _cmd(service) -> list[str]:
    c = service["command"]
    return shlex.split(c) if isinstance(c, str) else [str(x) for x in c]


def test_services(compose):
    names = set(compose["services"])
    assert {"access", "router", "plant", "recorder"} <= names
    assert {f"agent{i}" for i in range(1, 11)} <= names
    assert len(names) == 14


def test_every_command_is_a_dess_subcommand(compose):
    parser = build_parser()
    sub = next(a for a in parser._actions if a.__class__.__name__ == "_SubParsersAction")
    for name, svc in compose["services"].items():
        argv = _cmd(svc)
        assert argv[0] in sub.choices, (name, argv[0])
        args = parser.parse_args(argv)               # SystemExit(2) if an option is wrong
        assert callable(args.func), name


VOLUMES = ["./logs:/app/logs", "./scenarios:/app/scenarios:ro", "./access:/app/access"]


@pytest.fixture(scope="module")
def access_files(compose, tmp_path_factory):
    """The access service's own command, run here: the files every other service opens."""
    import json
    from dess.cli import main
    argv = _cmd(compose["services"]["access"])
    out = tmp_path_factory.mktemp("compose") / "access"
    i = argv.index("--out")
    assert argv[i + 1] == "access" and "--force" in argv     # fresh credentials every `up`
    assert main([*argv[:i + 1], str(out), *argv[i + 2:]]) == 0
    return {p.stem: json.loads(p.read_text()) for p in out.glob("*.json5")}


def test_wiring(compose, access_files):
    parser = build_parser()
    svcs = compose["services"]
    acc = parser.parse_args(_cmd(svcs["access"]))
    assert acc.command == "access" and acc.hub_dir == "/app/access"
    router = parser.parse_args(_cmd(svcs["router"]))
    assert router.command == "router" and router.access == "access/hub.json5"
    assert router.listen is None and not router.insecure       # the file's endpoint, auth on
    hub = access_files["hub"]
    port = re.search(r":(\d+)$", hub["listen"]["endpoints"][0])[1]
    assert hub["transport"]["auth"]["usrpwd"]["dictionary_file"] == "/app/access/users.txt"
    assert hub["access_control"]["enabled"] and \
        hub["access_control"]["default_permission"] == "deny"
    runs, ids = set(), []
    for name, svc in svcs.items():
        a = parser.parse_args(_cmd(svc))
        assert svc["volumes"] == VOLUMES, name
        if name in ("router", "access"):
            continue
        assert a.connect is None and not a.insecure, name
        role = {"record": "recorder", "plant": "plant"}.get(a.command) or f"agent-{a.id}"
        assert a.access == f"access/{role}.json5", name
        conf = access_files[role]
        assert conf["connect"]["endpoints"] == [f"tcp/router:{port}"], name
        assert conf["transport"]["auth"]["usrpwd"]["user"] == role
        runs.add(a.run)
        deps = svc.get("depends_on", {})
        assert "router" in deps, name
        assert deps["access"] == {"condition": "service_completed_successfully"}, name
        if a.command == "agent":
            ids.append(int(a.id))
    assert runs == {acc.run}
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


def test_committed_file_is_dess_compose_of_its_scenario(monkeypatch):
    from dess.commands.compose import compose_text
    monkeypatch.chdir(REPO)
    assert (REPO / "docker-compose.yml").read_text() == compose_text("scenarios/compose.toml"), \
        "run: dess compose > docker-compose.yml"


def test_compose_scales_to_the_case(tmp_path):
    """Kundur's four machines (tests/data/kundur): four agent services, each command a valid
    dess command, and the access service writes the identities of exactly those agents with
    the case's derived graph as their read permissions."""
    import json
    from dess.cli import main
    from dess.commands.compose import compose_text
    scen = tmp_path / "k.toml"
    kundur = REPO / "tests" / "data" / "kundur"
    scen.write_text(f'[model]\ncase = "{kundur}"\n[event]\nfault_bus = 8\ntrip = []\n')
    doc = yaml.safe_load(compose_text(str(scen)))
    svcs = {k: v for k, v in doc["services"].items() if not v.get("profiles")}   # not the cluster's
    assert set(svcs) == {"access", "router", "plant", "recorder", "agent1", "agent2", "agent3",
                         "agent4"}
    parser = build_parser()
    for name, svc in svcs.items():
        a = parser.parse_args(_cmd(svc))
        if a.command == "agent":
            assert a.id == name[len("agent"):] and a.access == f"access/agent-{a.id}.json5"
            assert a.scenario_file == str(scen)
    argv = _cmd(svcs["access"])
    assert argv[argv.index("--case") + 1] == str(kundur) and "--agents" in argv
    i = argv.index("--out")
    out = tmp_path / "access"
    assert main([*argv[:i + 1], str(out), *argv[i + 2:]]) == 0
    assert sorted(p.stem for p in out.glob("agent-*.json5")) == [f"agent-{i}" for i in range(1, 5)]
    hub = json.loads((out / "hub.json5").read_text())
    from dess.config.scenario import Scenario
    from topology.for_case import graph_for
    g = graph_for(Scenario(case=str(kundur)))
    rules = {r["id"]: r for r in hub["access_control"]["rules"]}
    for i in g.ids:                  # agent i may read the measurements of its graph neighbours
        keys = {k for r in rules.values() if f"agent-{i}" in r["id"] for k in r["key_exprs"]}
        for j in g.neighbours(i):
            assert f"dess/compose/gen/{j}/meas" in keys, (i, j, keys)
        for j in set(g.ids) - set(g.neighbours(i)) - {i}:
            assert f"dess/compose/gen/{j}/meas" not in keys, (i, j)


def test_cluster_profile(compose_all):
    """profile cluster: a Dask scheduler, workers that reach it by its service name, and a study
    through it, on an image built with the cluster extra (dask distributed)."""
    import tomllib
    svcs = {k: v for k, v in compose_all["services"].items() if "cluster" in v.get("profiles", [])}
    assert set(svcs) == {"dask-scheduler", "dask-worker", "study"}
    sched, worker, study = svcs["dask-scheduler"], svcs["dask-worker"], svcs["study"]
    assert sched["entrypoint"] == worker["entrypoint"] == ["dask"]
    assert _cmd(sched)[:3] == ["scheduler", "--port", "8786"] and "8786:8786" in sched["ports"]
    assert _cmd(worker)[:2] == ["worker", "tcp://dask-scheduler:8786"] and worker["deploy"]["replicas"] >= 2
    a = build_parser().parse_args(_cmd(study))            # a dess subcommand (the image's entrypoint)
    assert a.command == "study" and a.scheduler == "tcp://dask-scheduler:8786" and "entrypoint" not in study
    assert a.scheduler_timeout >= 30                      # the workers start with it
    assert "./studies:/app/studies:ro" in study["volumes"] and a.file.startswith("studies/")
    assert (REPO / a.file).is_file()
    extras = tomllib.loads((REPO / "pyproject.toml").read_text())["project"]["optional-dependencies"]
    for svc in svcs.values():
        assert svc["build"]["args"]["EXTRAS"] == "[cluster]" and svc["image"] == "dess-cluster:latest"
    assert any(d.startswith("dask[distributed]") for d in extras["cluster"])
    assert re.search(r'^ARG EXTRAS=""', (REPO / "Dockerfile").read_text(), re.M)
