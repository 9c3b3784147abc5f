"""The participant's flow through the protocol, decided here and nowhere else.

Pure: no asyncio, sockets, threads, files or SQL. The live side (`app.live`) feeds it
input and time and carries out what it returns; the store (`app.store`) persists the
operations it returns.
"""

from app.flow.avatar import KeyInput, integrate
from app.flow.ops import Advance, EndPhase, Op, ResumePhase, StartPhase, SubmitQuestionnaire
from app.flow.participant import IllegalMove, Move, ParticipantFlow, Progress, SceneView, TickResult, Transition, preflight_failures
from app.flow.phase import PhaseState, make_phase, restore_phase
from app.flow.plan import PhasePlan, Plan, derive_seed, make_plan, phase_step, plan_of, rotation_conditions
from app.flow.steps import (
    END,
    Lifecycle,
    PhaseStatus,
    SessionStatus,
    Step,
    StepKind,
    entry_status,
    next_step,
    plan_steps,
    status_text,
)
from model.protocol import ROTATION

__all__ = [
    "END",
    "Advance",
    "EndPhase",
    "IllegalMove",
    "KeyInput",
    "Lifecycle",
    "Move",
    "Op",
    "ParticipantFlow",
    "PhasePlan",
    "PhaseState",
    "PhaseStatus",
    "Plan",
    "Progress",
    "ROTATION",
    "ResumePhase",
    "SceneView",
    "SessionStatus",
    "StartPhase",
    "Step",
    "StepKind",
    "SubmitQuestionnaire",
    "TickResult",
    "Transition",
    "derive_seed",
    "entry_status",
    "integrate",
    "make_phase",
    "make_plan",
    "next_step",
    "phase_step",
    "plan_of",
    "plan_steps",
    "preflight_failures",
    "restore_phase",
    "rotation_conditions",
    "status_text",
]
