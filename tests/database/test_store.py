"""Saving and loading error databases: round trip, atomicity, and clear errors for bad files."""

from __future__ import annotations

import json
import zipfile
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from tomoscope.atmosphere.profileset import ProfileSet
from tomoscope.database import store
from tomoscope.database.model import ComparisonProfile, ErrorDatabase, ErrorTable
from tomoscope.database.store import (
    DatabaseError,
    StaleDatabaseError,
    default_database_path,
    load_database,
    read_header,
    save_database,
)
from tomoscope.fourier import ENGINE_VERSION, SystemConfig


def constructed_db(n: int = 7, with_wind: bool = True) -> ErrorDatabase:
    """A database whose every number is known (not computed by the engine)."""
    rng = np.random.default_rng(42)
    h = np.arange(12) * 250.0
    j = rng.lognormal(-33.0, 1.0, (n, h.size))
    meta = pd.DataFrame({
        "id": [f"P{i:03d}" for i in range(n)],
        "time": [f"2018-04-27T0{i}:00:00Z" if i % 2 else "" for i in range(n)],
        "night": ["2018-04-27"] * n,
        "source": ["constructed ünïcode"] * n,
        "quality": np.arange(n, dtype=float) / 2,
    })
    wind = rng.uniform(2, 30, (n, h.size)) if with_wind else None
    ps = ProfileSet(h, j, meta, wind)
    ast = np.array([0.5, 1.0, 4.0])
    total = rng.uniform(50, 500, (n, 3))
    noise = total * 0.3
    errors = ErrorTable(ast, total, np.sqrt(total**2 - noise**2), noise,
                        rng.uniform(0, 1e-3, (n, 3)))
    comp = ComparisonProfile(
        "eso35-median", "eso35", np.array([30.0, 140.0, 281.0]), np.array([1e-13, 2e-14, 3e-15]),
        ErrorTable(ast, np.array([[1.0, 2.0, 3.0]]), np.array([[0.5, 1.5, 2.5]]),
                   np.array([[0.1, 0.2, 0.3]])),
        {"source": "ESO-258292", "n": np.int64(3)})
    system = SystemConfig(n_lgs=4, lgs_altitude_m=None, noise_rad2=0.25)
    return ErrorDatabase(ps, ps.parameters(), errors, system, ENGINE_VERSION,
                         comparisons=[comp], info={"build": {"inputs": {"profiles": "x.csv"}},
                                                   "note": "constructed"})


def assert_same(a: ErrorDatabase, b: ErrorDatabase) -> None:
    np.testing.assert_array_equal(a.profiles.heights_m, b.profiles.heights_m)
    np.testing.assert_array_equal(a.profiles.cn2dh, b.profiles.cn2dh)
    if a.profiles.wind_speed_m_s is None:
        assert b.profiles.wind_speed_m_s is None
    else:
        np.testing.assert_array_equal(a.profiles.wind_speed_m_s, b.profiles.wind_speed_m_s)
    pd.testing.assert_frame_equal(a.profiles.meta, b.profiles.meta, check_dtype=False)
    pd.testing.assert_frame_equal(a.parameters, b.parameters)
    for k in ("asterisms_arcmin", "total_nm", "tomography_nm", "noise_nm", "rel_error_estimate"):
        np.testing.assert_array_equal(getattr(a.errors, k), getattr(b.errors, k))
    assert a.system == b.system
    assert a.engine_version == b.engine_version
    assert len(a.comparisons) == len(b.comparisons)
    for ca, cb in zip(a.comparisons, b.comparisons, strict=True):
        assert (ca.name, ca.kind) == (cb.name, cb.kind)
        np.testing.assert_array_equal(ca.heights_m, cb.heights_m)
        np.testing.assert_array_equal(ca.cn2dh, cb.cn2dh)
        np.testing.assert_array_equal(ca.errors.total_nm, cb.errors.total_nm)
        np.testing.assert_array_equal(ca.errors.noise_nm, cb.errors.noise_nm)


def test_round_trip_keeps_everything(tmp_path: Path) -> None:
    db = constructed_db()
    path = save_database(db, tmp_path / "db.npz")
    back = load_database(path)
    assert_same(db, back)
    assert back.comparisons[0].info == {"source": "ESO-258292", "n": 3}
    assert back.info["note"] == "constructed"
    assert back.info["build"] == {"inputs": {"profiles": "x.csv"}}
    assert back.errors.column(4.0)[2] == db.errors.total_nm[2, 2]


def test_round_trip_without_wind_and_resave(tmp_path: Path) -> None:
    db = constructed_db(with_wind=False)
    save_database(db, tmp_path / "a.npz")
    once = load_database(tmp_path / "a.npz")
    save_database(once, tmp_path / "b.npz")  # what was loaded saves again unchanged
    assert_same(db, load_database(tmp_path / "b.npz"))
    assert "path" not in read_header(tmp_path / "b.npz")["info"]


def test_file_is_plain_npz_without_pickles(tmp_path: Path) -> None:
    path = save_database(constructed_db(), tmp_path / "db.npz")
    with np.load(path, allow_pickle=False) as z:
        assert "profiles.cn2dh" in z.files
        for name in z.files:
            assert z[name].dtype != object
    header = read_header(path)
    assert header["format"] == "tomoscope-error-database"
    assert header["engine_version"] == ENGINE_VERSION
    assert header["system"]["n_lgs"] == 4 and header["system"]["lgs_altitude_m"] is None


def test_small_db_fixture_is_a_loaded_file(small_db, small_db_path: Path) -> None:
    assert small_db.info["path"] == str(small_db_path)
    assert small_db.errors.total_nm.shape == (len(small_db), 3)
    assert np.isfinite(small_db.errors.total_nm).all()


# -- atomicity --------------------------------------------------------------------------------
def test_failed_save_leaves_old_file_and_no_temp(tmp_path: Path,
                                                 monkeypatch: pytest.MonkeyPatch) -> None:
    path = tmp_path / "db.npz"
    old = constructed_db(3)
    save_database(old, path)
    before = path.read_bytes()

    def half_then_fail(fh, **arrays):
        fh.write(b"PK\x03\x04 partial content")
        raise OSError("disk full")

    monkeypatch.setattr(store.np, "savez_compressed", half_then_fail)
    with pytest.raises(OSError, match="disk full"):
        save_database(constructed_db(5), path)
    assert path.read_bytes() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["db.npz"]


def test_save_goes_through_a_rename_in_the_same_directory(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    seen = []
    real = store.atomic_write.__globals__["os"].replace

    def spy(src, dst):
        seen.append((Path(src), Path(dst)))
        # at the moment of the rename the temporary file is complete
        assert len(load_database(src).profiles) == 7
        real(src, dst)

    monkeypatch.setattr(store.atomic_write.__globals__["os"], "replace", spy)
    save_database(constructed_db(), tmp_path / "db.npz")
    assert len(seen) == 1
    src, dst = seen[0]
    assert src.parent == dst.parent == tmp_path and src != dst


# -- bad files ---------------------------------------------------------------------------------
def _expect(path: Path, pattern: str, cls: type[Exception] = DatabaseError) -> DatabaseError:
    with pytest.raises(cls) as info:
        load_database(path)
    msg = str(info.value)
    assert str(path) in msg, msg
    assert pattern in msg, msg
    assert info.value.path == path
    return info.value


def test_missing_file(tmp_path: Path) -> None:
    _expect(tmp_path / "nope.npz", "no such database file")


def test_foreign_files(tmp_path: Path) -> None:
    text = tmp_path / "profiles.csv"
    text.write_text("id,0,250\na,1e-13,2e-14\n")
    _expect(text, "not a tomoscope database")
    other = tmp_path / "other.npz"
    np.savez(other, x=np.ones(3))
    _expect(other, "not a tomoscope database")
    fake = tmp_path / "fake.npz"
    np.savez(fake, **{"tomoscope.header": np.frombuffer(b'{"format": "something-else"}',
                                                        dtype=np.uint8)})
    _expect(fake, "not a tomoscope database")
    empty = tmp_path / "empty.npz"
    empty.write_bytes(b"")
    _expect(empty, "not a tomoscope database")


@pytest.mark.parametrize("fraction", [0.1, 0.5, 0.9, 0.999])
def test_truncated_file(tmp_path: Path, fraction: float) -> None:
    path = save_database(constructed_db(), tmp_path / "db.npz")
    data = path.read_bytes()
    path.write_bytes(data[: int(len(data) * fraction)])
    _expect(path, "truncated or damaged")


def _rewrite(path: Path, change) -> None:
    """Rewrite the zip with ``change(name, bytes) -> bytes`` applied to every member."""
    with zipfile.ZipFile(path) as zin:
        items = [(i.filename, zin.read(i.filename)) for i in zin.infolist()]
    with zipfile.ZipFile(path, "w") as zout:
        for name, raw in items:
            zout.writestr(name, change(name, raw))


def test_changed_numbers_fail_the_checksum(tmp_path: Path) -> None:
    path = save_database(constructed_db(), tmp_path / "db.npz")

    def bump(name: str, raw: bytes) -> bytes:
        if name != "errors.total_nm.npy":
            return raw
        buf = bytearray(raw)
        buf[-3] ^= 0x01  # a valid .npy with one number changed: only the checksum sees it
        return bytes(buf)

    _rewrite(path, bump)
    _expect(path, "checksum mismatch in 'errors.total_nm'")


def test_flipped_byte_in_compressed_data(tmp_path: Path) -> None:
    path = save_database(constructed_db(50), tmp_path / "db.npz")
    data = bytearray(path.read_bytes())
    with zipfile.ZipFile(path) as z:
        info = z.getinfo("profiles.cn2dh.npy")
    # inside the member's compressed payload (after its local header)
    data[info.header_offset + 100 + info.compress_size // 2] ^= 0xFF
    path.write_bytes(bytes(data))
    _expect(path, "damaged")


def _edit_header(path: Path, **changes) -> None:
    def edit(name: str, raw: bytes) -> bytes:
        if name != "tomoscope.header.npy":
            return raw
        import io

        hdr = json.loads(np.load(io.BytesIO(raw)).tobytes().decode())
        hdr.update(changes)
        out = io.BytesIO()
        np.save(out, np.frombuffer(json.dumps(hdr).encode(), dtype=np.uint8))
        return out.getvalue()

    _rewrite(path, edit)


def test_unknown_schema_version(tmp_path: Path) -> None:
    db = constructed_db()
    db.schema_version = 99
    path = save_database(db, tmp_path / "db.npz")
    _expect(path, "unknown database schema version 99")


def test_edited_header_fails_the_checksum(tmp_path: Path) -> None:
    path = save_database(constructed_db(), tmp_path / "db.npz")
    _edit_header(path, system={**SystemConfig().to_dict(), "noise_rad2": 0.0})
    _expect(path, "checksum mismatch")


def test_stale_engine_version(tmp_path: Path) -> None:
    db = constructed_db()
    db.engine_version = "0.0.1-old"
    path = save_database(db, tmp_path / "db.npz")
    err = _expect(path, "stale error database", StaleDatabaseError)
    assert isinstance(err, StaleDatabaseError)
    assert err.file_engine_version == "0.0.1-old"
    assert err.current_engine_version == ENGINE_VERSION
    assert "tomoscope build" in str(err)
    back = load_database(path, allow_stale=True)
    assert back.info["stale"] is True and back.engine_version == "0.0.1-old"
    assert_same(db, back)


def test_default_database_path_follows_data_dir(tmp_path: Path,
                                                monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("TOMOSCOPE_DATA_DIR", str(tmp_path))
    assert default_database_path() == tmp_path / "default.npz"


# -- stored files, opened by memory map ---------------------------------------------------------
@pytest.fixture
def map_every_member(monkeypatch: pytest.MonkeyPatch) -> None:
    """Map members of any size (by default only those of 1 MiB and more are mapped)."""
    monkeypatch.setattr(store, "_MAP_MIN_MEMBER_BYTES", 1)


def test_stored_file_is_memory_mapped_and_equal(tmp_path: Path, map_every_member) -> None:
    db = constructed_db(40)
    path = save_database(db, tmp_path / "db.npz", compress=False)
    with zipfile.ZipFile(path) as z:
        assert {i.compress_type for i in z.infolist()} == {zipfile.ZIP_STORED}
    mapped = load_database(path, mmap=True)
    assert {"profiles.cn2dh", "profiles.wind_speed_m_s", "errors.total_nm"} <= set(
        mapped.info["mapped"])
    for a in (mapped.profiles.cn2dh, mapped.errors.total_nm):
        assert isinstance(a, np.memmap) and not a.flags.writeable
        # the array data start on a 64-byte boundary of the file
        assert (a.offset if hasattr(a, "offset") else 0) % 64 == 0
    assert_same(db, mapped)
    assert_same(db, load_database(path, mmap=False))  # read as usual, the same numbers
    with np.load(path, allow_pickle=False) as z:  # a plain .npz for any reader
        np.testing.assert_array_equal(z["profiles.cn2dh"], db.profiles.cn2dh)
    # what a mapped database saves again is the same file's contents
    again = save_database(mapped, tmp_path / "again.npz", compress=False)
    assert read_header(again)["checksum"] == read_header(path)["checksum"]


def test_mapped_open_checks_what_it_maps_and_verify_checks_the_profiles(
        tmp_path: Path, map_every_member) -> None:
    path = save_database(constructed_db(40), tmp_path / "db.npz", compress=False)
    good = path.read_bytes()

    def flip(member: str) -> None:
        data = bytearray(good)
        a = load_database(path, mmap=True)
        arr = {"errors.total_nm": a.errors.total_nm, "profiles.cn2dh": a.profiles.cn2dh}[member]
        data[arr.offset + 5] ^= 0x01
        del a, arr
        path.write_bytes(bytes(data))

    flip("errors.total_nm")
    with pytest.raises(DatabaseError, match="checksum mismatch in 'errors.total_nm'"):
        load_database(path, mmap=True)
    path.write_bytes(good)
    flip("profiles.cn2dh")
    # the profile arrays are not read (nor hashed) by a mapped open; a full check sees them
    assert load_database(path, mmap=True).info["mapped"]
    with pytest.raises(DatabaseError, match="checksum mismatch in 'profiles.cn2dh'"):
        store.verify_database(path)
    with pytest.raises(DatabaseError, match="profiles.cn2dh"):
        load_database(path, mmap=False)  # read: the zip's own CRC sees it first


@pytest.mark.parametrize("fraction", [0.5, 0.9, 0.999])
def test_truncated_stored_file(tmp_path: Path, fraction: float, map_every_member) -> None:
    path = save_database(constructed_db(40), tmp_path / "db.npz", compress=False)
    data = path.read_bytes()
    path.write_bytes(data[: int(len(data) * fraction)])
    with pytest.raises(DatabaseError, match="truncated or damaged"):
        load_database(path, mmap=True)
