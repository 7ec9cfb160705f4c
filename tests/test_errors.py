"""Every package's user-error family derives from the one root that the CLI catches."""

from __future__ import annotations

import pytest

from evorobogami import cli
from evorobogami.errors import EvorobogamiError
from evorobogami.evolution.errors import EvolutionError
from evorobogami.files import FileRefusedError
from evorobogami.render.errors import RenderError
from evorobogami.sim.errors import SimError
from evorobogami.study.errors import StudyError


@pytest.mark.parametrize("family", [SimError, RenderError, StudyError, EvolutionError, FileRefusedError])
def test_each_error_family_derives_from_the_root(family: type[Exception]) -> None:
    assert issubclass(family, EvorobogamiError)


def test_the_cli_prints_an_error_of_the_root_as_one_line_and_exits_2(monkeypatch, capsys) -> None:
    """A family the CLI was never told about (a new package's) is caught too, because it derives from the root."""

    class NewFamilyError(EvorobogamiError):
        pass

    def handler(args: object) -> int:
        raise NewFamilyError("the new package refuses this")

    parser = cli.build_parser()
    args = parser.parse_args(["simulate", "x.json"])
    monkeypatch.setattr(args, "handler", handler)
    monkeypatch.setattr(cli.OneLineParser, "parse_args", lambda self, argv=None: args)
    assert cli.main(["simulate", "x.json"]) == 2
    assert capsys.readouterr().err == "evorobogami simulate: error: the new package refuses this\n"
