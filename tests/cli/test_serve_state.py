"""Servers on one machine keep their state apart by default, and say so when they share it."""

from __future__ import annotations

from pathlib import Path

import pytest

from tomoscope.api.settings import Settings
from tomoscope.cli import serve


def test_default_state_is_per_port_and_sharing_is_warned(tmp_path: Path, monkeypatch, capsys):
    monkeypatch.setenv("HOME", str(tmp_path))
    monkeypatch.delenv("TOMOSCOPE_STATE_DIR", raising=False)
    a, b = Settings(port=8101), Settings(port=8102)
    assert a.resolved_state_dir() != b.resolved_state_dir()
    assert a.resolved_state_dir().parent == b.resolved_state_dir().parent
    monkeypatch.setattr(serve, "_STATE_LOCKS", [])
    serve._claim_state_dir(a)
    serve._claim_state_dir(b)
    assert "another tomoscope server" not in capsys.readouterr().err
    # a second server told to use the first one's folder (its lock is held open)
    serve._claim_state_dir(Settings(port=8103, state_dir=a.resolved_state_dir()))
    err = capsys.readouterr().err
    assert "another tomoscope server uses" in err and "--state-dir" in err
    for fh in serve._STATE_LOCKS:
        fh.close()  # type: ignore[attr-defined]


def test_the_state_of_the_former_single_default_is_pointed_to(tmp_path, monkeypatch, capsys):
    monkeypatch.setenv("HOME", str(tmp_path))
    monkeypatch.delenv("TOMOSCOPE_STATE_DIR", raising=False)
    (tmp_path / ".cache" / "tomoscope-state" / "uploads").mkdir(parents=True)
    monkeypatch.setattr(serve, "_STATE_LOCKS", [])
    serve._claim_state_dir(Settings(port=8104))
    assert "--state-dir" in capsys.readouterr().err
    for fh in serve._STATE_LOCKS:
        fh.close()  # type: ignore[attr-defined]


pytestmark = pytest.mark.filterwarnings("ignore::ResourceWarning")
