from dhcvt.cli import main


def test_no_command_is_a_usage_error(capsys):
    assert main([]) == 2
    assert "usage" in capsys.readouterr().err.lower()


def test_group_without_subcommand_shows_the_group_help(capsys):
    assert main(["fit"]) == 2
    err = capsys.readouterr().err
    assert "usage: dhcvt fit" in err and "friction" in err and "hysteresis" in err


def test_every_command_has_help(capsys):
    import pytest

    for words in (["acquire"], ["apply"], ["demo"], ["export"], ["validate"], ["serve-sim"],
                  ["fit", "friction"], ["fit", "hysteresis"], ["datasets", "ls"], ["datasets", "import"]):
        with pytest.raises(SystemExit) as exc:
            main(words + ["--help"])
        assert exc.value.code == 0
        assert "usage: dhcvt " + " ".join(words) in capsys.readouterr().out


def _command_words():
    from dhcvt.cli import _command_modules

    return [list(mod.COMMAND) for mod in _command_modules()]


def _eager_help(words):
    import argparse

    from dhcvt.cli import build_parser

    parser = build_parser()
    for word in words:
        sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
        parser = sub.choices[word]
    return parser.format_help()


def test_a_command_registered_on_demand_has_the_help_of_the_whole_parser(capsys, monkeypatch):
    # main() registers only the arguments of the command given; its help is the one the whole
    # parser (every command registered, as the manual's CLI page walks it) gives.
    import pytest

    monkeypatch.setenv("COLUMNS", "100")
    for words in _command_words():
        with pytest.raises(SystemExit) as exc:
            main(words + ["--help"])
        assert exc.value.code == 0
        assert capsys.readouterr().out == _eager_help(words), words


def test_help_starts_without_the_heavy_libraries():
    # `dhcvt --help` and `dhcvt demo --help` in a fresh interpreter import none of pandas, scipy,
    # numba, matplotlib (they took about 2 s of every start when each command module imported them).
    import subprocess
    import sys

    heavy = ("pandas", "scipy", "numba", "matplotlib")
    code = ("import sys\nfrom dhcvt.cli import main\n"
            "for argv in (['--help'], ['demo', '--help']):\n"
            "    try:\n        main(argv)\n    except SystemExit as exc:\n        assert exc.code == 0, exc.code\n"
            f"print('imported:', ','.join(m for m in {heavy!r} if m in sys.modules))\n")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, timeout=60)
    assert "usage: dhcvt demo" in done.stdout
    assert done.stdout.rstrip().splitlines()[-1] == "imported:"


def test_options_before_the_command_word_still_select_it(capsys):
    import pytest

    with pytest.raises(SystemExit) as exc:
        main(["--debug", "demo", "--help"])
    assert exc.value.code == 0
    assert "--workers" in capsys.readouterr().out
