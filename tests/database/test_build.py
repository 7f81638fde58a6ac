"""Building error databases in process: numbers, parameters, comparisons, progress and resume."""

from __future__ import annotations

import io
import json
from pathlib import Path

import numpy as np
import pytest

from tomoscope.atmosphere.reference import ESO35_NAMES, reference_profile
from tomoscope.database import build as dbbuild
from tomoscope.database.build import build_database, terminal_progress
from tomoscope.fourier import SystemConfig, SystemConfigError, tomographic_error

AST = (1.0, 4.0)
N = 45
CHUNK = 8  # 6 chunks, the last one short


@pytest.fixture(scope="module")
def profiles(make_small_profiles):
    return make_small_profiles(N, 2, seed=11)


@pytest.fixture(scope="module")
def direct(profiles):
    """The engine on all profiles in one call: what chunking must not change."""
    return tomographic_error(profiles.heights_m, profiles.cn2dh, SystemConfig(), AST)


@pytest.fixture(scope="module")
def plain(profiles):
    return build_database(profiles, None, AST, chunk_size=CHUNK, comparisons=False)


def assert_same_errors(a, b) -> None:
    for k in ("total_nm", "tomography_nm", "noise_nm", "rel_error_estimate"):
        np.testing.assert_array_equal(getattr(a, k), getattr(b, k), err_msg=k)


def test_chunked_build_equals_one_engine_call(plain, direct, profiles) -> None:
    np.testing.assert_array_equal(plain.asterisms_arcmin, AST)
    for k in ("total_nm", "tomography_nm", "noise_nm"):
        np.testing.assert_allclose(getattr(plain.errors, k), getattr(direct, k),
                                   rtol=1e-12, err_msg=k)
    # the stored split adds up: total² = tomography² + noise²
    e = plain.errors
    np.testing.assert_allclose(e.total_nm**2, e.tomography_nm**2 + e.noise_nm**2, rtol=1e-10)
    assert plain.info["build"]["n_chunks"] == 6
    assert plain.info["build"]["executor"] == "in-process"
    assert plain.engine_version == dbbuild.ENGINE_VERSION
    assert plain.system == SystemConfig()


def test_parameters_and_profiles_are_the_inputs(plain, profiles) -> None:
    np.testing.assert_array_equal(plain.profiles.cn2dh, profiles.cn2dh)
    np.testing.assert_array_equal(plain.profiles.ids, profiles.ids)
    expected = profiles.parameters()
    assert list(plain.parameters.columns) == list(expected.columns)
    np.testing.assert_allclose(plain.parameters["r0_m"], expected["r0_m"], rtol=0)


def test_parameters_in_row_blocks_equal_one_call(profiles) -> None:
    one = profiles.parameters()
    assert dbbuild.profile_parameters(profiles, rows=7).equals(one)  # several blocks, a short one
    assert one["tau0_ms"].notna().all()
    # one non-finite wind: no tau0 for any profile, as in one call
    odd = profiles.subset(slice(None))
    odd.wind_speed_m_s = odd.wind_speed_m_s.copy()
    odd.wind_speed_m_s[len(odd) - 1, 0] = np.nan
    got = dbbuild.profile_parameters(odd, rows=7)
    assert got.equals(odd.parameters()) and got["tau0_ms"].isna().all()


def test_errors_grow_with_asterism(plain) -> None:
    # wider asterism, worse tomography: the paper's first finding, on every profile here
    assert (plain.errors.tomography_nm[:, 1] > plain.errors.tomography_nm[:, 0]).all()


def test_comparisons_evaluated_with_the_same_engine_and_system(profiles) -> None:
    system = SystemConfig(noise_rad2=0.5)
    logs: list[str] = []
    db = build_database(profiles, system, AST, chunk_size=CHUNK, log=logs.append)
    by_name = {c.name: c for c in db.comparisons}
    for name in ESO35_NAMES:
        ref = reference_profile(name)
        c = by_name[name]
        assert c.kind == "eso35"
        np.testing.assert_array_equal(c.heights_m, ref.heights_m)
        direct = tomographic_error(ref.heights_m, ref.cn2dh, system, AST)
        np.testing.assert_allclose(c.errors.total_nm[0], direct.total_nm, rtol=1e-12)
        assert c.errors.total_nm.shape == (1, 2)
    kinds = {c.kind for c in db.comparisons}
    assert {"cluster-mean", "cluster-medoid"} <= kinds
    assert "category" in kinds or any("category means skipped" in m for m in logs)
    medoids = [c for c in db.comparisons if c.kind == "cluster-medoid"]
    assert medoids
    for c in medoids:  # a medoid is a real profile and carries that profile's errors
        row = int(np.flatnonzero(np.all(profiles.cn2dh == c.cn2dh, axis=1))[0])
        np.testing.assert_allclose(c.errors.total_nm[0], db.errors.total_nm[row], rtol=1e-12)


def test_progress_reports_every_chunk(profiles) -> None:
    calls: list[tuple[int, int]] = []
    build_database(profiles, None, (1.0,), chunk_size=CHUNK, comparisons=False,
                   progress=lambda d, n: calls.append((d, n)))
    assert calls == [(0, N), (8, N), (16, N), (24, N), (32, N), (40, N), (45, N)]


class _Stop(Exception):
    pass


def test_interrupted_build_resumes_from_finished_chunks(tmp_path: Path, profiles, plain,
                                                        monkeypatch: pytest.MonkeyPatch) -> None:
    workdir = tmp_path / "db.npz.partial"

    def stop_after_three(done: int, total: int) -> None:
        if done >= 3 * CHUNK:
            raise _Stop

    with pytest.raises(_Stop):
        build_database(profiles, None, AST, chunk_size=CHUNK, comparisons=False,
                       workdir=workdir, progress=stop_after_three)
    assert sorted(p.name for p in workdir.glob("chunk-*.npz")) == [
        "chunk-00000.npz", "chunk-00001.npz", "chunk-00002.npz"]
    manifest = json.loads((workdir / "manifest.json").read_text())
    assert manifest["n_chunks"] == 6 and manifest["asterisms_arcmin"] == list(AST)

    computed: list[int] = []
    real = dbbuild.evaluate_chunk

    def counting(h, j, *args):
        computed.append(j.shape[0])
        return real(h, j, *args)

    monkeypatch.setattr(dbbuild, "evaluate_chunk", counting)
    logs: list[str] = []
    db = build_database(profiles, None, AST, chunk_size=CHUNK, comparisons=False,
                        workdir=workdir, log=logs.append)
    assert computed == [8, 8, 5]  # only the three missing chunks
    assert db.info["build"]["n_chunks_resumed"] == 3
    assert any("resuming: 3 of 6 chunks" in m for m in logs)
    assert_same_errors(db.errors, plain.errors)


def test_mismatched_manifest_starts_over(tmp_path: Path, profiles, plain) -> None:
    workdir = tmp_path / "w"
    build_database(profiles, None, (1.0,), chunk_size=CHUNK, comparisons=False, workdir=workdir)
    logs: list[str] = []
    db = build_database(profiles, None, AST, chunk_size=CHUNK, comparisons=False,
                        workdir=workdir, log=logs.append)
    assert any("different inputs" in m and "starting over" in m for m in logs), logs
    assert db.info["build"]["n_chunks_resumed"] == 0
    assert_same_errors(db.errors, plain.errors)


def test_other_system_is_other_inputs(profiles) -> None:
    a = dbbuild.inputs_digest(profiles, SystemConfig(), AST, chunk_size=8, rtol=2e-3)
    assert a == dbbuild.inputs_digest(profiles, SystemConfig(), AST, chunk_size=8, rtol=2e-3)
    assert a != dbbuild.inputs_digest(profiles, SystemConfig(noise_rad2=2.0), AST, chunk_size=8,
                                      rtol=2e-3)
    changed = profiles.subset(slice(None))
    changed.cn2dh[3, 5] *= 1.0 + 1e-15
    assert a != dbbuild.inputs_digest(changed, SystemConfig(), AST, chunk_size=8, rtol=2e-3)


def test_damaged_chunk_is_computed_again(tmp_path: Path, profiles, plain) -> None:
    workdir = tmp_path / "w"
    build_database(profiles, None, AST, chunk_size=CHUNK, comparisons=False, workdir=workdir)
    (workdir / "chunk-00004.npz").write_bytes(b"PK\x03\x04garbage")
    logs: list[str] = []
    db = build_database(profiles, None, AST, chunk_size=CHUNK, comparisons=False,
                        workdir=workdir, log=logs.append)
    assert db.info["build"]["n_chunks_resumed"] == 5
    assert any("chunk-00004.npz: unreadable" in m for m in logs)
    assert_same_errors(db.errors, plain.errors)


def test_bad_inputs_name_the_field(profiles) -> None:
    with pytest.raises(SystemConfigError, match="asterism_diameter_arcmin"):
        build_database(profiles, None, (1.0, 30.0), comparisons=False)
    with pytest.raises(ValueError, match="chunk_size"):
        build_database(profiles, None, AST, chunk_size=0, comparisons=False)
    with pytest.raises(ValueError, match="asterisms_arcmin"):
        build_database(profiles, None, (), comparisons=False)
    with pytest.raises(TypeError, match="executor"):
        build_database(profiles, None, AST, executor=object(), comparisons=False)


class _TTY(io.StringIO):
    def isatty(self) -> bool:
        return True


def test_progress_bar_only_on_a_terminal() -> None:
    with terminal_progress(io.StringIO()) as bar:
        assert bar is None
    out = _TTY()
    with terminal_progress(out) as bar:
        assert bar is not None
        bar(0, 100)
        bar(50, 100)
        bar(100, 100)
    assert "100/100" in out.getvalue()
