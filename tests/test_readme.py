"""The README's picture of the services is the one the topology file makes."""

from pathlib import Path

from services.common.topology import mermaid

README = (Path(__file__).resolve().parents[1] / "README.md").read_text()


def test_readme_shows_the_current_topology():
    assert f"```mermaid\n{mermaid()}\n```" in README


def test_readme_quick_start_is_two_make_commands():
    assert "make run" in README and "make test" in README


def test_readme_is_short_enough_to_read():
    assert len(README.splitlines()) <= 200
