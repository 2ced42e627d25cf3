"""Every input file is read by dess.config.files (read_input / read_input_text / read_toml): a
missing file, a folder, bad TOML and non-UTF-8 TOML are one usage error naming the file."""
import pytest

from dess.config.errors import UsageError


def _readers():
    from dess.config.scenario import load_scenario
    from dess.log.reader import read_file
    from dess.runtime.links_config import load_links
    from dess.studies.study import load_study
    from plant_server.cases.matpower import read_m
    from plant_server.cases.psse_dyr import read_dyr
    from plant_server.cases.psse_raw import read_raw
    from topology.graph import load_graph
    return {"scenario file": load_scenario, "log": read_file, "links file": load_links,
            "study file": load_study, "MATPOWER file": read_m, "dyr file": read_dyr,
            "raw file": read_raw, "topology file": load_graph}


@pytest.mark.parametrize("what", list(_readers()))
def test_a_missing_or_unreadable_file_is_one_usage_error(tmp_path, what):
    read = _readers()[what]
    name = "x.toml" if what in ("scenario file", "links file", "study file", "topology file") else "x.bin"
    for p, why in ((tmp_path / name, "No such file"), (tmp_path, "Is a directory")):
        if p == tmp_path and what == "topology file":
            continue                        # a folder is not a .toml name: "unknown topology"
        with pytest.raises(UsageError) as e:
            read(str(p))
        prefix = "cannot read " + ("" if what == "log" else what + " ")
        assert str(e.value).startswith(f"{prefix}{p}: {why}"), str(e.value)


@pytest.mark.parametrize("what", ["links file", "study file", "topology file"])
def test_toml_that_is_not_toml_or_not_utf8(tmp_path, what):
    read = _readers()[what]
    for n, data in enumerate((b"a = = 1\n", b"name = \"\xff\"\n")):
        p = tmp_path / f"bad{n}.toml"
        p.write_bytes(data)
        with pytest.raises(UsageError, match=f"^{what} .*bad{n}.toml is not valid TOML: "):
            read(str(p))
