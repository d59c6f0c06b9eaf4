"""The columnar per-measurement log (ins_gnss/update_log.py): what goes in comes out as the
same UpdateRecord, through growth, truncation (a re-run) and mixed innovation sizes."""
import numpy as np
import pytest

from ins_gnss.update_log import UpdateLog, UpdateRecord


def _records(n, rng):
    kinds = ("gnss_position", "gnss_velocity", "nhc", "barometer")
    out = []
    for k in range(n):
        kind = kinds[k % 4]
        dof = {"nhc": 2, "barometer": 1}.get(kind, 3)
        dz = rng.normal(size=dof)
        if k % 7 == 0:
            dz[0] = np.nan                      # a refused measurement keeps its NaN innovation
        out.append(UpdateRecord(float(k) * 0.1, k // 2, float(rng.chisquare(dof)), dof, dz,
                                bool(k % 3), bool(k % 5 == 0), 1.0 + (k % 4) * 0.5, kind))
    return out


def _append(log, r):
    log.append(r.time, r.index, r.nis, r.dof, r.innovation, r.accepted, r.recovery,
               r.noise_scale, r.kind)


def _same(a, b):
    assert (a.time, a.index, a.nis, a.dof, a.accepted, a.recovery, a.noise_scale, a.kind) == \
           (b.time, b.index, b.nis, b.dof, b.accepted, b.recovery, b.noise_scale, b.kind)
    np.testing.assert_array_equal(a.innovation, b.innovation)


def test_entries_survive_growth_and_truncation():
    rng = np.random.default_rng(3)
    records = _records(1000, rng)
    log = UpdateLog(capacity=4)                 # forces many doublings
    for r in records[:700]:
        _append(log, r)
    del log[600:]                               # a re-run forgets the last 100
    for r in records[600:]:
        _append(log, r)
    assert len(log) == 1000
    for a, b in zip(log, records):
        _same(a, b)
    _same(log[-1], records[-1])
    assert [r.kind for r in log[10:14]] == [r.kind for r in records[10:14]]
    np.testing.assert_array_equal(log.column("nis"), [r.nis for r in records])
    assert log.kind_mask("nhc").sum() == 250 and not log.kind_mask("zupt").any()
    nhc = [r for r in records if r.kind == "nhc"]
    np.testing.assert_array_equal(log.nis_per_dof("nhc"), [r.nis / r.dof for r in nhc])
    assert log.nis_per_dof("zupt").size == 0


def test_columns_are_read_only_and_only_tail_deletion_is_allowed():
    log = UpdateLog()
    _append(log, _records(1, np.random.default_rng(0))[0])
    with pytest.raises(ValueError):
        log.column("time")[0] = 5.0
    with pytest.raises(TypeError):
        del log[0]
    with pytest.raises(IndexError):
        log[1]


def test_adaptive_noise_is_summarized_from_the_columns():
    """Fixes whose file sigma is 4x too small, with [gnss] adaptive_noise: the per-fix table
    (pipeline.update_records, read from the log's columns) carries the noise scale, and the
    run's summary line reports it."""
    from ins_gnss import datafiles, simulate
    from ins_gnss.pipeline import gnss_quality, navigate, update_records

    from support.scenarios import as_inputs

    result = simulate.simulate(profile="car", duration=120.0, imu_rate=100.0, gnss_rate=1.0,
                               imu_errors="mems", gnss_sigma_h=2.0, gnss_sigma_v=2.0, seed=8)
    imu, gnss, config = as_inputs(result)
    gnss = datafiles.GnssData(gnss.path, gnss.time, gnss.lat, gnss.lon, gnss.height,
                       gnss.sigma_ned / 4.0, gnss.vel_ned, gnss.sigma_vel)
    summary = navigate(config.with_values({"gnss": {"adaptive_noise": True}}), imu, gnss)
    table = update_records(summary.navigator)
    assert len(table) == len(list(table)) > 100
    assert table.noise_scale.max() > 4.0 and table.noise_scale.min() == 1.0
    # the summary names the learnt scales: the position R's near the truth's 16
    assert "noise scales learnt at the end: R position x" in summary.describe()
    assert 4.0 < summary.navigator.gate.scales.beta("gnss_position") < 40.0
    quality = gnss_quality(summary.navigator)
    np.testing.assert_array_equal(quality["noise_scale"], table.noise_scale)
    assert [r.noise_scale for r in table] == table.noise_scale.tolist()


def test_buffered_entries_read_and_cut_like_stored_ones():
    """Entries are buffered before they move into the columns (update_log.BUFFERED): a read or
    a cut between two moves sees every entry, a cut inside the buffer or the columns keeps
    exactly the first k, and the innovations' diag(S) follow their entries."""
    from ins_gnss.update_log import BUFFERED
    rng = np.random.default_rng(5)
    records = _records(3 * BUFFERED, rng)
    variances = [rng.random(r.dof) for r in records]
    log = UpdateLog(capacity=8)
    for cut, (r, v) in enumerate(zip(records, variances)):
        log.append(r.time, r.index, r.nis, r.dof, r.innovation, r.accepted, r.recovery,
                   r.noise_scale, r.kind, variance=v)
        if cut == BUFFERED + 40:
            assert len(log) == cut + 1
            _same(log[-1], r)                              # read while buffered
            np.testing.assert_array_equal(log.innovation_variance(cut), v)
    assert len(log) == len(records)
    for keep in (2 * BUFFERED + 10, BUFFERED + 3, 17):     # in the buffer, then the columns
        del log[keep:]
        assert len(log) == keep
    for r, v in zip(records[17:], variances[17:]):
        log.append(r.time, r.index, r.nis, r.dof, r.innovation, r.accepted, r.recovery,
                   r.noise_scale, r.kind, variance=v)
    assert len(log) == len(records)
    for k, (a, r) in enumerate(zip(log, records)):
        _same(a, r)
        np.testing.assert_array_equal(log.innovation_variance(k), variances[k])
    np.testing.assert_array_equal(log.column("dof"), [r.dof for r in records])


def test_a_negative_cut_counts_the_buffered_entries():
    """del log[-k:] forgets the last k entries, buffered or not."""
    records = _records(300, np.random.default_rng(9))
    log = UpdateLog()
    for r in records[:5]:
        _append(log, r)
    del log[-2:]
    assert len(log) == 3 and [e.time for e in log] == [r.time for r in records[:3]]
    for r in records[3:]:
        _append(log, r)
    del log[-40:]                       # across the move into the columns (256)
    assert len(log) == 260
    for a, b in zip(log, records[:260]):
        _same(a, b)
