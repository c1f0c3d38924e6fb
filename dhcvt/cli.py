"""Entry point of the ``dhcvt`` program.

Subcommands live in :mod:`dhcvt.commands` (one module each, discovered at start). Errors exit
non-zero with a one-line message on stderr; ``--debug`` shows the traceback instead.

Start-up: a command module imports only the standard library at module level, so discovering
all of them is cheap; a command's arguments are registered (``register``, which may import the
libraries for its choices and defaults) only when its word is on the command line, so
``dhcvt --help`` lists every command and ``dhcvt demo --help`` imports neither pandas, scipy,
numba nor matplotlib.
"""

from __future__ import annotations

import argparse
import importlib
import pkgutil
import sys
from collections.abc import Callable, Sequence
from types import ModuleType
from typing import Any

import dhcvt
import dhcvt.commands

EXIT_USAGE = 2
EXIT_FAILURE = 1

#: Help of the command words that only group subcommands.
GROUP_HELP = {
    ("datasets",): "list, show, recover, import datasets and export their signals (ls, show, recover, import, signals)",
    ("fit",): "fit models from datasets or tables (friction, hysteresis)",
}


def _command_modules() -> list[ModuleType]:
    mods = []
    for info in sorted(pkgutil.iter_modules(dhcvt.commands.__path__), key=lambda i: i.name):
        mod = importlib.import_module(f"dhcvt.commands.{info.name}")
        if hasattr(mod, "COMMAND"):
            mods.append(mod)
    return mods


class _CommandParser(argparse.ArgumentParser):
    """The parser of one command: its arguments are added when it first parses (or at once)."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self._pending: Callable[[argparse.ArgumentParser], None] | None = None

    def defer(self, register: Callable[[argparse.ArgumentParser], None]) -> None:
        """Add the arguments with ``register(self)`` just before the first parse."""
        self._pending = register

    def complete(self) -> None:
        """Add the deferred arguments now (once)."""
        register, self._pending = self._pending, None
        if register is not None:
            register(self)

    def parse_known_args(self, args: Any = None, namespace: Any = None) -> Any:
        self.complete()
        return super().parse_known_args(args, namespace)


def build_parser(*, lazy: bool = False) -> argparse.ArgumentParser:
    """The full argument parser, with one sub-parser per command word.

    Parameters
    ----------
    lazy : bool
        Register a command's arguments only when the parser selects it (what :func:`main` does:
        the start-up then imports only what the command given needs). Default: register every
        command's arguments now (the whole parser, e.g. to walk every command's help).
    """
    parser = argparse.ArgumentParser(
        prog="dhcvt",
        description="Identification and hysteresis compensation for the DH-CVT rig.",
    )
    parser.add_argument("--version", action="version", version=f"dhcvt {dhcvt.__version__}")
    parser.add_argument("--debug", action="store_true", help="show tracebacks on errors")
    top = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_CommandParser)
    groups: dict[tuple[str, ...], argparse._SubParsersAction] = {(): top}
    parsers: dict[tuple[str, ...], argparse.ArgumentParser] = {}
    for mod in _command_modules():
        words = tuple(mod.COMMAND)
        for depth in range(1, len(words)):
            prefix = words[:depth]
            if prefix not in groups:
                text = GROUP_HELP.get(prefix, f"{prefix[-1]} commands")
                group_parser = groups[prefix[:-1]].add_parser(prefix[-1], help=text, description=text)
                group_parser.set_defaults(_help_parser=group_parser)
                parsers[prefix] = group_parser
                groups[prefix] = group_parser.add_subparsers(dest="_".join(prefix) + "_command", metavar="COMMAND",
                                                             parser_class=_CommandParser)
        sub = groups[words[:-1]].add_parser(words[-1], help=mod.HELP, description=mod.HELP)
        assert isinstance(sub, _CommandParser)
        sub.defer(mod.register)
        if not lazy:
            sub.complete()
        sub.set_defaults(_run=mod.run)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Run ``dhcvt`` with ``argv`` (default: ``sys.argv[1:]``); return the exit code."""
    parser = build_parser(lazy=True)
    args = parser.parse_args(argv)
    run = getattr(args, "_run", None)
    if run is None:
        getattr(args, "_help_parser", parser).print_help(sys.stderr)
        return EXIT_USAGE
    try:
        return int(run(args) or 0)
    except KeyboardInterrupt:
        print("dhcvt: interrupted", file=sys.stderr)
        return 130
    except (ValueError, RuntimeError, OSError, KeyError) as exc:
        if args.debug:
            raise
        name = type(exc).__name__
        print(f"dhcvt: error: {name}: {exc}", file=sys.stderr)
        return EXIT_FAILURE


if __name__ == "__main__":  # python -m dhcvt.cli ... (python -m dhcvt works too)
    sys.exit(main())
