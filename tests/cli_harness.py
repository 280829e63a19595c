"""Running a command's main() in the test's own process: the same code as
the console script, without a new interpreter (imports cost seconds)."""
from __future__ import annotations


def run(main, capsys, *args):
    """(exit code, stderr) of a command run in this process."""
    capsys.readouterr()
    try:
        code = main([str(a) for a in args])
    except SystemExit as exc:           # argparse's own refusals
        code = exc.code
    err = capsys.readouterr().err
    assert "Traceback" not in err
    return code, err
