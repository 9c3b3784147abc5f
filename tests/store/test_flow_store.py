"""The flow and a real store agree: what the flow left in the database restores the same flow.

A participant goes through the whole protocol with every row and operation written to a
real SQLite file; after every move the flow is rebuilt from the store, as after a crash.
"""

from __future__ import annotations

from pathlib import Path

from app.flow import ParticipantFlow, SessionStatus, StepKind, Transition
from app.schemas import ParticipantCreate
from app.settings import Settings
from app.store import Store
from model.params import DT

ANSWERS = {"safety": "4", "likeability": "5", "in_my_way": "2", "understood_me": "3", "comments": ""}


def _restored(store: Store, settings: Settings) -> ParticipantFlow:
    assert store.writer is not None and store.writer.flush()
    snap = store.load_participant("R")
    assert snap is not None
    flow, ops = ParticipantFlow.restore(snap, settings, 0.0)
    assert ops == (), ops  # the store is in line with the flow: nothing to repair
    return flow


def test_after_every_move_the_store_gives_back_the_same_flow(tmp_path: Path) -> None:
    settings = Settings(data=tmp_path, familiarization_walks=2, practice_walks=2)
    store = Store(settings, writer=True)
    try:
        store.create_participant(ParticipantCreate(id="R", conditions="psi=0.01,RW", seed=3))
        flow = _restored(store, settings)
        mono, wall = 10.0, 1000.0
        restarts = 0

        def carry_out(tr: Transition) -> None:
            for op in tr.ops:
                assert store.submit(op).result(5) is True, op  # every compare-and-set holds
            flow.accept(tr)

        while flow.status is not SessionStatus.END:
            if flow.step.kind is StepKind.QUESTIONNAIRE:
                carry_out(flow.submit_questionnaire(flow.step.trial, ANSWERS, wall))
            else:
                carry_out(flow.start(wall, mono))
                for i in range(10_000):
                    mono, wall = mono + DT, wall + DT
                    if i % 3 == 2:
                        flow.skip_task()
                    res = flow.tick(mono, wall)
                    store.writer.append(res.row.cells())  # type: ignore[union-attr]
                    if res.transition is not None:
                        carry_out(res.transition)
                        break
                    if i == 4:  # a crash mid-phase: the restored flow continues where this one is
                        again = _restored(store, settings)
                        assert again.status is SessionStatus.PAUSED and again.step == flow.step
                        assert (again.phase.run.task_index, again.phase.run.tick) == (flow.phase.run.task_index, flow.phase.run.tick)  # type: ignore[union-attr]
                        assert again.pose == flow.pose
                        restarts += 1
            again = _restored(store, settings)
            assert again.progress == flow.progress, flow.step
        assert restarts == 4  # familiarization, practice, two trials
        rec = store.get_participant("R")
        assert rec is not None and (rec.step, rec.status) == ("end", "done")
        assert {p.status for p in store.phases("R")} == {"done"}
        assert len(store.questionnaire_answers("R")) == 2 * len(ANSWERS)
    finally:
        store.close()
