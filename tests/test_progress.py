"""The progress bar of long phases (relight.batch.progress.Bar) and the progress of `relight radiosity`."""

import io

import pytest

from relight.batch.progress import Bar


class Tty(io.StringIO):
    def isatty(self):
        return True


def test_bar_on_a_terminal_is_one_line_updated_in_place():
    out = Tty()
    bar = Bar(3, "form factors", out, unit="patches")
    for _ in range(3):
        bar.advance()
    bar.finish("relight: form factors in 0.0 s")
    text = out.getvalue()
    assert "\r" in text and "relight: form factors [" in text and "3/3" in text and "patches/s" in text
    assert "ETA" in text
    assert text.count("\n") == 1 and text.endswith("\r\033[Krelight: form factors in 0.0 s\n")


def test_fraction_bar_shows_percent_and_never_goes_back():
    out = Tty()
    bar = Bar(None, "solving", out)
    bar.set(0.5)
    bar.set(0.25)
    assert bar.count == 0.5 and "50%" in out.getvalue()
    bar.set(2.0)
    bar.finish()
    assert bar.count == 1.0 and "100%" in out.getvalue()
    assert "\n" not in out.getvalue() and out.getvalue().endswith("\r\033[K")


def test_bar_off_a_terminal_prints_a_bounded_number_of_lines():
    out = io.StringIO()
    bar = Bar(1000, "form factors", out)
    bar.log_every = 0.0
    for _ in range(1000):
        bar.advance()
    bar.finish("relight: done")
    lines = out.getvalue().splitlines()
    assert "\r" not in out.getvalue() and 2 <= len(lines) <= 11 and lines[-1] == "relight: done"
    assert lines[0].startswith("relight: form factors: 100/1000, ")
    # a short phase: only its last line
    out = io.StringIO()
    bar = Bar(None, "solving", out)
    for k in range(100):
        bar.set(k / 100)
    bar.finish("relight: solved")
    assert out.getvalue() == "relight: solved\n"


def test_quiet_bar_writes_nothing():
    out = Tty()
    bar = Bar(5, "x", out, quiet=True)
    bar.advance(5)
    bar.finish()
    assert out.getvalue() == ""


@pytest.mark.parametrize("quiet", [False, True])
def test_radiosity_command_prints_progress_to_stderr_and_writes_the_exr(tmp_path, capsys, quiet):
    import OpenImageIO as oiio

    from relight.cli import build_parser

    out = tmp_path / "r.exr"
    argv = ["radiosity", "cornell", "-o", str(out), "--mesh", "280", "--tol", "1e9", "--bands", "4"]
    args = build_parser().parse_args([*argv, "--width", "16", "--height", "16"] + (["-q"] if quiet else []))
    assert args.run(args) == 0
    err = capsys.readouterr().err
    if quiet:
        assert err == ""
    else:
        assert "form factors (hemicube)" in err and "solved spectral (4 bands)" in err
        assert "solved spectral reference (76 samples)" in err
        assert "solved bilinear" in err and f"wrote {out}" in err
        assert "\r" not in err and len(err.splitlines()) <= 20
    assert oiio.ImageBuf(str(out)).spec().width == 16
