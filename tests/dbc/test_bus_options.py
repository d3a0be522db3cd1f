"""``dbc/bus_options.py``: python-can's bus options declared without importing python-can
parse exactly as :func:`can.cli.add_bus_arguments`'s, and name the same interfaces."""

import argparse
import contextlib
import io

import can
import can.cli
import can.interfaces
import pytest

from dbc.bus_options import BUILTIN_INTERFACES, add_bus_arguments


def _ours() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="ours")
    add_bus_arguments(parser)
    return parser


def _python_cans() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="python-can")
    can.cli.add_bus_arguments(parser)
    return parser


def test_the_builtin_interfaces_are_python_cans() -> None:
    assert tuple(sorted(can.interfaces.BACKENDS)) == BUILTIN_INTERFACES
    assert set(BUILTIN_INTERFACES) <= can.VALID_INTERFACES


def test_the_same_options_with_the_same_destinations_defaults_and_help() -> None:
    def table(parser: argparse.ArgumentParser) -> list[tuple[object, ...]]:
        return [(tuple(a.option_strings), a.dest, a.default, a.nargs, a.type, a.help)
                for a in parser._actions if a.dest != "help"]

    assert table(_ours()) == table(_python_cans())


@pytest.mark.parametrize("argv", [
    [],
    ["-i", "socketcan", "-c", "can0", "-b", "500000"],
    ["--interface", "virtual", "--channel", "ehfdi", "--fd", "--data-bitrate", "2000000"],
    ["-i", "vector", "-c", "1", "--bus-kwargs", "app_name=MyCanApp", "serial=1234",
     "receive_own_messages=True"],
    ["--timing", "f_clock=8000000", "tseg1=5", "tseg2=2", "sjw=2", "brp=2", "nof_samples=1"],
])
def test_parses_as_python_can_does(argv: list[str]) -> None:
    with contextlib.redirect_stdout(io.StringIO()):  # python-can's --timing prints the timing
        assert vars(_ours().parse_args(argv)) == vars(_python_cans().parse_args(argv))


@pytest.mark.parametrize("argv", [["-i", "no_such_interface"], ["--bus-kwargs", "1x=2"],
                                  ["--timing", "f_clock=8000000"], ["-b", "fast"]])
def test_refuses_what_python_can_refuses(argv: list[str]) -> None:
    for parser in (_ours(), _python_cans()):
        with contextlib.redirect_stderr(io.StringIO()) as err, \
                pytest.raises(SystemExit) as exit_:
            parser.parse_args(argv)
        assert exit_.value.code == 2, parser.prog
        assert "error: argument" in err.getvalue()


def test_an_unknown_interface_is_named_with_the_valid_ones() -> None:
    with contextlib.redirect_stderr(io.StringIO()) as err, pytest.raises(SystemExit):
        _ours().parse_args(["-i", "no_such_interface"])
    assert "invalid choice: 'no_such_interface' (choose from 'canalystii'" in err.getvalue()
