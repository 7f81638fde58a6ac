"""``tomoscope tiptop`` without the ``tiptop`` extra, and on bad input (TipTop itself runs in
tests/service/test_tiptop_run.py)."""

from __future__ import annotations

import pytest

from tomoscope.cli.main import main
from tomoscope.service import tiptop


def test_without_the_extra_exit_2_naming_it(tmp_path, monkeypatch, capsys) -> None:  # type: ignore[no-untyped-def]
    monkeypatch.setattr(tiptop, "available", lambda: False)
    f = tmp_path / "p.ini"
    f.write_text("[atmosphere]\nSeeing = 0.7\n")
    assert main(["tiptop", str(f)]) == 2
    err = capsys.readouterr().err
    assert "pip install 'tomoscope[tiptop]'" in err and err.count("\n") == 1


@pytest.mark.parametrize(("args", "field"), [
    (["--asterism", "12"], "--asterism"),
    (["--id", "nope"], "--id"),
])
def test_bad_input_exit_2_naming_the_option(tmp_path, monkeypatch, capsys, args, field) -> None:  # type: ignore[no-untyped-def]
    monkeypatch.setattr(tiptop, "available", lambda: True)
    monkeypatch.setattr(tiptop, "profile_budget", lambda *a, **k: pytest.fail("ran TipTop"))
    f = tmp_path / "p.ini"
    f.write_text("[atmosphere]\nSeeing = 0.7\nCn2Heights = [0, 5000]\nCn2Weights = [0.7, 0.3]\n")
    assert main(["tiptop", str(f), *args]) == 2
    assert field in capsys.readouterr().err
