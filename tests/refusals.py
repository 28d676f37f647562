"""How the `autotraces-*` commands refuse bad input: one line on stderr, exit status 2."""

import pytest


def refusal(capsys, main, *args) -> str:
    """Run `main(*args)`, which must refuse; returns the one line it printed."""
    capsys.readouterr()
    with pytest.raises(SystemExit) as stop:
        main(*args)
    assert stop.value.code == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert lines, "the command refused without saying why"
    return lines[-1]
