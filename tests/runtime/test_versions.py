"""The dess.versions record names the installed packages (mcap >= 1.6 exports __version__)."""
from importlib.metadata import version

import dess
from dess.runtime.versions import versions_metadata


def test_versions_name_the_installed_packages():
    v = versions_metadata()
    assert v["dess"] == dess.__version__
    assert v["mcap"] == version("mcap") and v["zenoh"] == version("eclipse-zenoh")
