import json
from types import SimpleNamespace

import numpy as np
import pandas as pd
import pytest

from tomoscope.analysis import comparison as cmp
from tomoscope.atmosphere import profile as prof


def _same_partition(a, b):
    # two labelings agree up to a renaming of the clusters
    pairs = set(zip(a.tolist(), b.tolist(), strict=True))
    return len(pairs) == len(set(a.tolist())) == len(set(b.tolist()))


def test_clusters_recover_constructed_shapes(shaped):
    h, j, truth = shaped
    res = cmp.shape_clusters(j, h, n_clusters=3)
    assert _same_partition(res.labels, truth)
    assert res.sizes.tolist() == [40, 40, 40]


def test_clusters_with_sampled_linkage_assign_the_rest(shaped):
    h, j, truth = shaped
    res = cmp.shape_clusters(j, h, n_clusters=3, max_linkage=30, seed=2)
    assert res.sample_index.size == 30
    assert _same_partition(res.labels, truth)


def test_medoid_is_a_member_and_mean_is_the_members_mean(shaped):
    h, j, _ = shaped
    ids = [f"p{i}" for i in range(j.shape[0])]
    res = cmp.shape_clusters(j, h, n_clusters=5, ids=ids)
    means = [c for c in res.candidates if c.kind == "cluster-mean"]
    medoids = [c for c in res.candidates if c.kind == "cluster-medoid"]
    assert len(means) == len(medoids) == 5
    for c, (mean, med) in enumerate(zip(means, medoids, strict=True)):
        members = np.flatnonzero(res.labels == c)
        assert res.medoid_index[c] in members
        np.testing.assert_array_equal(med.cn2dh, j[res.medoid_index[c]])
        assert med.info["medoid_id"] == ids[res.medoid_index[c]]
        np.testing.assert_allclose(mean.cn2dh, j[members].mean(axis=0), rtol=1e-12)
        # the medoid minimises the summed squared feature distance to the other members
        x = cmp.shape_features(j[members])
        cost = ((x[:, None, :] - x[None, :, :]) ** 2).sum(axis=(1, 2))
        assert members[np.argmin(cost)] == res.medoid_index[c]
    assert sum(m.info["n_members"] for m in means) == j.shape[0]


def test_cluster_bad_input():
    h = np.arange(3) * 1000.0
    j = np.ones((4, 3))
    with pytest.raises(ValueError, match="n_clusters"):
        cmp.shape_clusters(j, h, n_clusters=5)
    with pytest.raises(ValueError, match="cn2dh"):
        cmp.shape_clusters(-j, h, n_clusters=2)


def _two_layer(j_total, gl):
    h = np.array([0.0, 5000.0])
    return h, np.stack([j_total * gl, j_total * (1 - gl)], axis=-1)


def test_categories_on_constructed_profiles():
    totals = np.array([1e-13, 2e-13, 3e-13, 4e-13] * 2)
    gls = np.array([0.9, 0.9, 0.9, 0.9, 0.3, 0.3, 0.6, 0.6])
    h, j = _two_layer(totals, gls)
    th = cmp.CategoryThresholds(good_r0_percentile=75, high_max_gl_fraction=0.5,
                                low_min_gl_fraction=0.8)
    masks = cmp.category_masks(j, h, thresholds=th)
    r0 = prof.r0_from_cn2dh(j)
    np.testing.assert_array_equal(masks["good"], r0 >= np.percentile(r0, 75))
    np.testing.assert_array_equal(masks["high"], gls <= 0.5)
    np.testing.assert_array_equal(masks["low"], gls >= 0.8)
    cands = {c.info["category"]: c for c in cmp.category_means(j, h, thresholds=th)}
    np.testing.assert_allclose(cands["low"].cn2dh, j[:4].mean(axis=0))
    np.testing.assert_allclose(cands["all"].cn2dh, j.mean(axis=0))
    assert cands["high"].info["n_members"] == 2
    # parameters passed in are used instead of recomputed
    params = pd.DataFrame({"r0_m": r0, "gl_fraction": gls})
    cands2 = cmp.category_means(j, h, params, th)
    np.testing.assert_allclose(cands2[2].cn2dh, cands["low"].cn2dh)


def test_identical_profiles_give_that_profile():
    h = np.array([0.0, 1000.0, 8000.0])
    one = np.array([2e-13, 5e-14, 4e-14])
    for c in cmp.category_means(np.tile(one, (6, 1)), h,
                                thresholds=cmp.CategoryThresholds(low_min_gl_fraction=0.5,
                                                                  high_max_gl_fraction=0.9)):
        np.testing.assert_allclose(c.cn2dh, one, rtol=1e-14)


def test_empty_category_names_its_threshold():
    h, j = _two_layer(np.array([1e-13, 2e-13]), np.array([0.9, 0.95]))
    with pytest.raises(ValueError, match="high_max_gl_fraction"):
        cmp.category_means(j, h, skip_empty=False)
    names = [c.info["category"] for c in cmp.category_means(j, h)]
    assert names == ["good", "low", "all"]


def test_eso35_candidates():
    c = cmp.eso35_candidates()
    assert [x.name for x in c] == ["eso35-median", "eso35-q1", "eso35-q2", "eso35-q3", "eso35-q4"]
    assert all(x.heights_m.size == 35 for x in c)


def _entry(name, kind, values, ast=(1.0, 2.0, 4.0)):
    v = np.asarray(values, float)[None, :]
    return SimpleNamespace(name=name, kind=kind,
                           errors=SimpleNamespace(asterisms_arcmin=np.asarray(ast), total_nm=v))


def test_comparison_table_on_known_values():
    e = np.stack([np.arange(1.0, 102.0), 2 * np.arange(1.0, 102.0)], axis=1)
    comps = [_entry("a", "eso35", [51.0, 999.0, 1.0], ast=(2.0, 4.0, 1.0)),
             _entry("m1", "cluster-mean", [10.0, 10.0, 10.0]),
             _entry("m2", "cluster-mean", [30.0, 30.0, 30.0])]
    # database columns are at 1' and 2'; entry "a" lists 2' first
    t = cmp.comparison_table(e, [1.0, 2.0], comps)
    db = t.rows[0]
    np.testing.assert_allclose(db.q1_nm, [26, 52])
    np.testing.assert_allclose(db.median_nm, [51, 102])
    a = t.rows[1]
    np.testing.assert_allclose(a.median_nm, [1.0, 51.0])
    np.testing.assert_allclose(a.percentile, [50 / 101, 100 * 25 / 101])  # 25 values below 51
    group = t.rows[-1]
    assert group.kind == "group" and group.n_profiles == 2
    np.testing.assert_allclose(group.median_nm, [20.0, 20.0])
    json.dumps(t.to_dict(), allow_nan=False)
    assert "median_nm_2" in t.to_frame().columns


def test_comparison_table_missing_asterism():
    with pytest.raises(ValueError, match="'a' has no error at 4"):
        cmp.comparison_table(np.ones((3, 1)), [4.0], [_entry("a", "eso35", [1, 2, 3],
                                                                 ast=(1, 2, 3))])
