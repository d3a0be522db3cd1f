"""python-can's bus options (``-i``, ``-c``, ``-b``, ``--fd``, ``--data-bitrate``,
``--timing``, ``--bus-kwargs``) without importing python-can.

:func:`can.cli.add_bus_arguments` defines these options, but importing ``can`` costs a
noticeable part of a second (its interfaces, typing, entry points): too much for
``ehfdi --help``, which only prints them. This module declares the same options with the
same names, destinations, defaults and help, and imports python-can only when an option
that needs it is parsed: ``--interface`` is checked against ``can.VALID_INTERFACES`` (its
built-in interfaces and any installed plugin's), ``--timing`` and ``--bus-kwargs`` are
converted by python-can's own actions. ``tests/dbc/test_bus_options.py`` compares both
parsers' results and the built-in list with python-can's.
"""

import argparse
from collections.abc import Sequence
from typing import Any

BUILTIN_INTERFACES: tuple[str, ...] = (
    "canalystii", "cantact", "etas", "gs_usb", "iscan", "ixxat", "kvaser", "neousys", "neovi",
    "nican", "nixnet", "pcan", "robotell", "seeedstudio", "serial", "slcan", "socketcan",
    "socketcand", "systec", "udp_multicast", "usb2can", "vector", "virtual")
"""python-can's built-in interfaces (``can.interfaces.BACKENDS``), shown in the help."""


class _Interface(argparse.Action):
    """``--interface``: one of python-can's interfaces, checked when given."""

    def __call__(self, parser: argparse.ArgumentParser, namespace: argparse.Namespace,
                 values: str | Sequence[Any] | None, option_string: str | None = None) -> None:
        import can

        valid = sorted(can.VALID_INTERFACES)
        if values not in valid:
            raise argparse.ArgumentError(self, f"invalid choice: {values!r} (choose from "
                                         + ", ".join(repr(v) for v in valid) + ")")
        setattr(namespace, self.dest, values)


class _PythonCanAction(argparse.Action):
    """An option converted by python-can's own action of that name in ``can.cli``."""

    python_can_action = ""

    def __call__(self, parser: argparse.ArgumentParser, namespace: argparse.Namespace,
                 values: str | Sequence[Any] | None, option_string: str | None = None) -> None:
        import can.cli

        action_class = getattr(can.cli, self.python_can_action)
        action = action_class(option_strings=self.option_strings, dest=self.dest,
                              nargs=self.nargs, default=self.default, metavar=self.metavar)
        action(parser, namespace, values, option_string)


class _Timing(_PythonCanAction):
    python_can_action = "_BitTimingAction"


class _BusKwargs(_PythonCanAction):
    python_can_action = "_BusKwargsAction"


def add_bus_arguments(parser: argparse.ArgumentParser) -> None:
    """python-can's own bus options (-i/-c/-b/--bus-kwargs ...), as
    :func:`can.cli.add_bus_arguments` defines them (without ``--filter``)."""
    group = parser.add_argument_group("bus arguments")
    group.add_argument(
        "-c", "--channel", dest="channel", default=argparse.SUPPRESS, metavar="CHANNEL",
        help=r"Most backend interfaces require some sort of channel. For "
        r"example with the serial interface the channel might be a rfcomm"
        r' device: "/dev/rfcomm0". With the socketcan interface valid '
        r'channel examples include: "can0", "vcan0".')
    group.add_argument(
        "-i", "--interface", dest="interface", default=argparse.SUPPRESS, action=_Interface,
        metavar="{" + ",".join(BUILTIN_INTERFACES) + "}",
        help="""Specify the backend CAN interface to use. If left blank,
                        fall back to reading from configuration files.""")
    group.add_argument(
        "-b", "--bitrate", dest="bitrate", type=int, default=argparse.SUPPRESS,
        metavar="BITRATE", help="Bitrate to use for the CAN bus.")
    group.add_argument(
        "--fd", dest="fd", default=argparse.SUPPRESS, action="store_true",
        help="Activate CAN-FD support")
    group.add_argument(
        "--data-bitrate", dest="data_bitrate", type=int, default=argparse.SUPPRESS,
        metavar="DATA_BITRATE", help="Bitrate to use for the data phase in case of CAN-FD.")
    group.add_argument(
        "--timing", dest="timing", action=_Timing, nargs=argparse.ONE_OR_MORE,
        default=argparse.SUPPRESS, metavar="TIMING_ARG",
        help="Configure bit rate and bit timing. For example, use "
        "`--timing f_clock=8_000_000 tseg1=5 tseg2=2 sjw=2 brp=2 nof_samples=1` for classical "
        "CAN or `--timing f_clock=80_000_000 nom_tseg1=119 nom_tseg2=40 nom_sjw=40 nom_brp=1 "
        "data_tseg1=29 data_tseg2=10 data_sjw=10 data_brp=1` for CAN FD. "
        "Check the python-can documentation to verify whether your "
        "CAN interface supports the `timing` argument.")
    group.add_argument(
        "--bus-kwargs", dest="bus_kwargs", action=_BusKwargs, nargs=argparse.ONE_OR_MORE,
        default=argparse.SUPPRESS, metavar="BUS_KWARG",
        help="Pass keyword arguments down to the instantiation of the bus class. "
        "For example, `-i vector -c 1 --bus-kwargs app_name=MyCanApp serial=1234` is "
        "equivalent to opening the bus with "
        "`can.Bus('vector', channel=1, app_name='MyCanApp', serial=1234)")
