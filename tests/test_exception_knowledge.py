"""The knowledge base on SQLite and on a real PostgreSQL server: chunked recording, finishing in
one transaction, refusals, crash recovery (a real SIGKILL), two cells sharing one base, outcomes."""

import os
import signal
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

from core.exceptions.correction import CorrectionRefused
from core.exceptions.knowledge import KnowledgeBase, NotFound, StateError
from loop_support import chunks, context, correction
from pg import pg_server, pg_url  # noqa: F401

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(params=["sqlite", "postgresql"])
def kb_url(request, tmp_path):
    if request.param == "sqlite":
        return f"sqlite:///{tmp_path}/kb.db"
    return request.getfixturevalue("pg_url")


def _record(kb, offset, duration=2.0, finish=True):
    cid = kb.add_context(context(offset), exception_id=7, skill="insertion")
    rid = kb.start_correction(cid, operator="tester")
    samples = correction(offset, duration=duration)
    for ch in chunks(samples):
        kb.append_chunk(rid, ch)
    if finish:
        kb.finish(rid)
    return cid, rid, samples


def test_record_in_chunks_finish_and_read_back(kb_url):
    kb = KnowledgeBase(kb_url)
    _, rid, samples = _record(kb, -0.006)
    info = kb.correction(rid)
    assert info.status == "finished" and info.n_samples == len(samples)
    assert info.duration_s == pytest.approx(2.0) and info.rate_hz == pytest.approx(200.0)
    assert info.resume_s == pytest.approx(0.08, abs=1e-4)
    assert info.displacement_base[0] == pytest.approx(-0.006, abs=1e-9)
    assert info.label == "x / x- / x-6" and info.level2 == "x-" and info.exception_id == 7
    assert info.finished_at is not None and info.finished_at.tzinfo is not None
    assert kb.correction(rid).finished_at >= kb.correction(rid).started_at
    np.testing.assert_array_equal(kb.samples(rid).data, samples.data)
    assert [d.correction_id for d in kb.demonstrations("x-")] == [rid]
    assert kb.demonstrations("y+") == []


def test_refusals_leave_nothing_half_written(kb_url):
    kb = KnowledgeBase(kb_url)
    cid = kb.add_context(context(-0.004))
    rid = kb.start_correction(cid)
    with pytest.raises(CorrectionRefused, match="no samples"):
        kb.finish(rid)
    with pytest.raises(CorrectionRefused, match="too short"):
        kb.finish(rid, last_chunk=correction(-0.004, duration=0.2))
    assert kb.correction(rid).status == "recording" and kb.correction(rid).n_samples == 0  # rolled back
    with pytest.raises(CorrectionRefused, match="Hz"):
        kb.finish(rid, last_chunk=correction(-0.004, duration=0.9, rate_hz=50))
    with pytest.raises(ValueError, match="at most 1.0 s"):
        kb.append_chunk(rid, correction(-0.004, duration=1.5))
    kb.append_chunk(rid, correction(-0.004, duration=0.5))
    with pytest.raises(ValueError, match="not after the last stored sample"):
        kb.append_chunk(rid, correction(-0.004, duration=0.5))
    assert kb.discard(rid).status == "discarded"
    assert len(kb.samples(rid)) == 0
    with pytest.raises(StateError, match="it is discarded"):
        kb.finish(rid)
    with pytest.raises(StateError, match="discarded"):
        kb.append_chunk(rid, correction(-0.004, duration=0.5, t0=5.0))
    assert kb.demonstrations("x-") == []
    with pytest.raises(NotFound, match="correction with id 999"):
        kb.correction(999)


def test_two_cells_share_one_knowledge_base(kb_url):
    cell1, cell2 = KnowledgeBase(kb_url, cell="cell-1"), KnowledgeBase(kb_url, cell="cell-2")
    _record(cell1, -0.006)  # recorded on cell 1 ...
    st = cell2.strategy_for(context(-0.006))  # ... resolves the same exception on cell 2
    assert st is not None and st.lateral_displacement_base[0] == pytest.approx(-0.006, abs=1e-6)
    _, rid_live, _ = _record(cell2, -0.004, finish=False)  # cell 2 is recording
    assert cell1.strategy_for(context(-0.005)).correction_ids == st.correction_ids  # unfinished: not used
    cell2.finish(rid_live)
    st5 = cell1.strategy_for(context(-0.005))
    assert st5.lateral_displacement_base[0] == pytest.approx(-0.005, abs=2e-5)
    cid = cell1.add_context(context(-0.005))
    use = cell1.record_use(cid, st5)
    cell2.record_outcome(use, succeeded=True)
    use2 = cell2.record_use(cid, st5)
    cell1.record_outcome(use2, succeeded=False, note="jammed")
    with pytest.raises(StateError, match="already ended: failed"):
        cell1.record_outcome(use2, succeeded=True)
    uses = cell2.uses("x-")
    assert [(u.id, u.cell, u.outcome) for u in uses] == [(use, "cell-1", "succeeded"), (use2, "cell-2", "failed")]
    assert uses[0].correction_ids == st5.correction_ids and sum(uses[0].weights) == pytest.approx(1.0)
    (stats,) = cell2.strategy_stats()
    assert (stats.level2, stats.n_corrections, stats.uses, stats.succeeded, stats.success_rate) == ("x-", 2, 2, 1, 0.5)


def test_restart_marks_only_its_own_open_recordings_incomplete(kb_url):
    a, b = KnowledgeBase(kb_url, cell="a"), KnowledgeBase(kb_url, cell="b")
    _, ra, sa = _record(a, -0.006, finish=False)
    _, rb, _ = _record(b, -0.004, finish=False)
    a.close()
    a2 = KnowledgeBase(kb_url, cell="a")  # cell a restarts
    assert a2.mark_incomplete_on_start() == [ra]
    assert a2.correction(ra).status == "incomplete" and len(a2.samples(ra)) == len(sa)
    assert b.correction(rb).status == "recording"  # the other cell's live recording is untouched
    b.finish(rb)
    assert a2.discard(ra).status == "discarded"


def test_delete_a_bad_demonstration(kb_url):
    kb = KnowledgeBase(kb_url)
    _, r4, _ = _record(kb, -0.004)
    _, r6, _ = _record(kb, -0.006)
    kb.delete_correction(r4)
    assert [d.correction_id for d in kb.demonstrations("x-")] == [r6]
    # the record stays, without its samples, so that its id is never handed out again
    assert kb.correction(r4).status == "deleted" and len(kb.samples(r4)) == 0
    st = kb.strategy_for(context(-0.005))
    assert st.correction_ids == (r6,)


_WRITER = textwrap.dedent("""
    import sys, time
    sys.path[:0] = [{root!r}, {tests!r}]
    from core.exceptions.knowledge import KnowledgeBase
    from loop_support import chunks, context, correction
    kb = KnowledgeBase({url!r}, cell="crashy")
    rid = kb.start_correction(kb.add_context(context(-0.006)))
    for k in range(1000):
        kb.append_chunk(rid, correction(-0.006, duration=0.095, rate_hz=200, t0=0.1 * k))
        print(rid, k + 1, flush=True)
        time.sleep(0.02)
""")


def test_sigkill_while_recording_keeps_every_committed_chunk(kb_url, tmp_path):
    kb = KnowledgeBase(kb_url, cell="crashy")
    _, done, done_samples = _record(kb, -0.004)  # a finished correction from before the crash
    script = tmp_path / "writer.py"
    script.write_text(_WRITER.format(root=str(ROOT), tests=str(ROOT / "tests"), url=kb_url))
    p = subprocess.Popen([sys.executable, str(script)], stdout=subprocess.PIPE, text=True,
                         env=dict(os.environ, PYTHONPATH=""))
    lines = []
    for line in p.stdout:
        lines.append(line.split())
        if len(lines) >= 8:
            break
    os.kill(p.pid, signal.SIGKILL)
    p.wait(timeout=10)
    rid, n_seen = int(lines[-1][0]), int(lines[-1][1])
    kb2 = KnowledgeBase(kb_url, cell="crashy")  # the restart
    assert kb2.mark_incomplete_on_start() == [rid]
    info = kb2.correction(rid)
    n_chunks = len(kb2.samples(rid)) // 20
    assert info.status == "incomplete" and n_chunks >= n_seen  # every acknowledged chunk is there
    assert len(kb2.samples(rid)) == info.n_samples == 20 * n_chunks  # and only whole chunks
    np.testing.assert_array_equal(kb2.samples(done).data, done_samples.data)  # the finished one intact
    assert kb2.correction(done).status == "finished"


def test_a_correction_keeps_its_stop_offset_and_an_older_base_gains_the_column(kb_url):
    """A correction's context stores where its exception stopped the tool relative to the target
    its magnitude was measured against, so a strategy needs no exception record of the cell that
    recorded it (strategy_for's lookup serves only rows stored without one); a knowledge base
    made before the column existed opens and gains it (only on SQLite here: the PostgreSQL base
    is shared by the tests and made by this version)."""
    kb = KnowledgeBase(kb_url)
    cid = kb.add_context(context(-0.004), exception_id=987654, skill="insertion", stop_offset_base=np.array([-0.002, 0.0005, 0.0]))
    rid = kb.start_correction(cid, operator="tester")
    for ch in chunks(correction(-0.002)):
        kb.append_chunk(rid, ch)
    kb.finish(rid)
    looked_up = []
    d = next(d for d in kb.demonstrations("x-") if d.correction_id == rid)
    np.testing.assert_allclose(d.stop_offset_base, [-0.002, 0.0005, 0.0])
    st = kb.strategy_for(context(-0.004), stop_offset=lambda e: looked_up.append(e) or np.zeros(3))
    assert st is not None and 987654 not in looked_up
    kb.close()


def test_a_knowledge_base_from_before_the_stop_offset_opens_and_gains_it(tmp_path):
    import sqlite3
    path = tmp_path / "old_kb.db"
    with sqlite3.connect(path) as c:  # kb_contexts as the version before made it
        c.execute("CREATE TABLE kb_contexts (id INTEGER PRIMARY KEY, exception_id INTEGER, skill VARCHAR(64), "
                  "label VARCHAR(128), level2 VARCHAR(64), magnitude_m FLOAT, ft_features JSON, confidences JSON, "
                  "novel BOOLEAN, created_at DATETIME)")
        c.execute("INSERT INTO kb_contexts (exception_id, skill, label, level2, magnitude_m, ft_features, confidences, "
                  "novel) VALUES (9, 'insertion', 'x / x- / x-4', 'x-', 0.004, '[]', '[]', 0)")
    kb = KnowledgeBase(f"sqlite:///{path}")
    assert kb.context(1).label == "x / x- / x-4"
    cid = kb.add_context(context(-0.005), stop_offset_base=np.array([0.001, 0.0, 0.0]))
    assert cid == 2
    kb.close()
    KnowledgeBase(f"sqlite:///{path}").close()  # a second start finds nothing to add


def test_the_across_estimate_round_trips_and_an_older_base_gets_its_column(tmp_path):
    """ExceptionContext.across_m is stored with its context (NaN as NULL); a base made before the
    column existed gets it added at open, its rows NULL (no estimate), nothing lost."""
    from dataclasses import replace

    import sqlalchemy as sa

    url = f"sqlite:///{tmp_path}/old.db"
    kb = KnowledgeBase(url)
    with_est = kb.add_context(replace(context(-0.005), across_m=0.0012))
    without = kb.add_context(context(-0.004))
    assert kb.context(with_est).across_m == pytest.approx(0.0012)
    assert np.isnan(kb.context(without).across_m)
    kb.close()
    eng = sa.create_engine(url)
    with eng.begin() as c:  # the base as an older version made it
        c.execute(sa.text('ALTER TABLE "kb_contexts" DROP COLUMN "across_m"'))
    eng.dispose()
    kb = KnowledgeBase(url)
    assert np.isnan(kb.context(with_est).across_m) and kb.context(without).label == "x / x- / x-4"
    assert kb.context(kb.add_context(replace(context(-0.006), across_m=-0.0003))).across_m == pytest.approx(-0.0003)
