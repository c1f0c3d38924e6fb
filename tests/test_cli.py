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
