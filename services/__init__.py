"""The gearmon service, in layers (docs/architecture.md, enforced by tests/test_layering.py):
errors.py and logs.py; settings/ and the libraries (measurements/, recording/, viewer/,
monitoring/), none of which imports a shell; the shells, nodes/ (one Zenoh process each) and tools/
(the offline commands); cli.py, the `gearmon` command line."""

from functools import lru_cache


@lru_cache(maxsize=1)
def gearmon_version() -> str:
    """The installed gearmon version, read once (recordings, sources and `gearmon --version` name it)."""
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("gearmon")
    except PackageNotFoundError:
        return "unknown"
