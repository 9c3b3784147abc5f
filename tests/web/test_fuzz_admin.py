"""Hostile input to every experimenter form and the JSON API of the real server.

Each example is one request. Whatever is sent, the server must answer with a 4xx and a
message, or (for input that happens to be valid) create exactly what was sent; it must
never answer 5xx, never stop answering, and never leave a half-created participant.
"""

from __future__ import annotations

import json
import math
import uuid
from collections import Counter
from collections.abc import Iterator
from typing import Any

import httpx
import pytest
from hypothesis import HealthCheck, event, example, given, settings, strategies as st

from admin_helpers import consistency_problems, csrf, field_errors, login, participant_ids, rows_of, stored
from hai_server import ADMIN_TOKEN, ServerProcess

FORM_FIELDS = (
    "id", "external_id", "age", "gender", "note", "seed", "assignment", "skip_familiarization", "skip_practice",
    "confirm_warnings", *(f"cond{r}_{p}" for r in (1, 2, 3) for p in ("kind", "psi", "c0", "a0")),
)  # fmt: skip

ODD = [
    "", " ", "0", "-0", "+.5", "1.", ".", "-", "e5", "1e999", "-1e999", "1e-400", "NaN", "nan", "-NaN", "inf", "-Infinity",
    "0x1f", "1_000", "٤٢", "４２", "𝟙", "ｎａｎ", "Ⅻ", "\u202e12", "\ufeff1", "1\u00a0", "\x00", "\x1b[31m", "1\n2", "  7  ",
    "9" * 40, "-" + "9" * 40, str(2**63), str(-(2**63)), "0.0000000000000000000001", "1" * 70, "a" * 65, "🤖" * 30,
    "<script>alert(1)</script>", "' OR 1=1 --", "../../etc/passwd", "%00", "&amp;", "P1&id=P2", "psi=0.01", "RW", "rw",
    "model", "manual", "rotation", "on", "off", "true", "yes", "1",
]  # fmt: skip

# No lone surrogates: a browser cannot send them (they are not UTF-8); raw bytes cover that.
text = st.text(st.characters(exclude_categories=("Cs",)), max_size=80)
values = st.one_of(
    st.sampled_from(ODD),
    text,
    st.floats(allow_nan=True, allow_infinity=True).map(repr),
    st.floats(allow_nan=True, allow_infinity=True).map(str),
    st.integers(-(10**30), 10**30).map(str),
    st.floats(-2, 2, allow_nan=False).map(lambda x: f"{x:.4f}"),  # often valid numbers
)
oversize = st.one_of(st.integers(65, 6000), st.integers(60000, 80000)).map(lambda n: "x" * n)  # 64 KiB body cap
hostile = st.one_of(values, oversize)
# A few fixed IDs come up again and again, so duplicates are tried too.
_fresh = st.uuids().map(lambda u: "F" + u.hex[:12])
ids = st.one_of(st.sampled_from(["F-dup-1", "F-dup-2", "0", "RW"]), _fresh, _fresh, _fresh)
plain_text = st.text(st.characters(exclude_categories=("Cs", "Cc")), max_size=60)
number_text = st.floats(-1, 1, allow_nan=False).map(repr)


@st.composite
def valid_forms(draw: st.DrawFn) -> dict[str, str]:
    form = {
        "id": draw(ids),
        "age": draw(st.one_of(st.just(""), st.integers(0, 120).map(str))),
        "gender": draw(st.sampled_from(["", "female", "male", "diverse", "prefer not to say"])),
        "note": draw(plain_text),
        "external_id": draw(st.one_of(st.just(""), st.from_regex(r"[A-Za-z0-9_.:@-]{1,20}", fullmatch=True))),
        "assignment": draw(st.sampled_from(["rotation", "manual"])),
    }
    for r in (1, 2, 3):
        kind = draw(st.sampled_from(["", "model", "RW"]))
        form[f"cond{r}_kind"] = kind
        if kind == "model":
            form[f"cond{r}_psi"] = draw(st.floats(-0.999, 0.999).map(repr))
            form[f"cond{r}_c0"] = draw(st.one_of(st.just(""), number_text))
            form[f"cond{r}_a0"] = draw(st.one_of(st.just(""), number_text))
    for k in ("skip_familiarization", "skip_practice"):
        if draw(st.booleans()):
            form[k] = "on"
    return form


@st.composite
def participant_forms(draw: st.DrawFn) -> dict[str, str]:
    """A valid form with 0-3 fields made hostile or missing, or plain chaos."""
    if draw(st.integers(0, 9)) == 0:
        form = draw(st.fixed_dictionaries({}, optional={k: hostile for k in FORM_FIELDS}))
    else:
        form = draw(valid_forms())
        for name in draw(st.lists(st.sampled_from(FORM_FIELDS), max_size=3, unique=True)):
            if draw(st.booleans()):
                form[name] = draw(hostile)
            else:
                form.pop(name, None)
    form.update(draw(st.dictionaries(text.filter(lambda k: k not in FORM_FIELDS and k != "csrf"), values, max_size=2)))
    return form


@pytest.fixture(scope="module")
def admin(server: ServerProcess) -> Iterator[Any]:
    c = login(server.base_url, server.admin_token)
    c.fuzz_csrf = csrf(c)  # type: ignore[attr-defined]
    try:
        yield c
        # After every test of this module, in whatever order (or subset) they ran.
        _assert_the_server_answers_and_the_database_is_sound(server, c)
    finally:
        c.close()


FUZZ = settings(
    max_examples=120,
    deadline=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large, HealthCheck.large_base_example],
)


def _assert_clean_refusal(r: httpx.Response) -> None:
    assert 400 <= r.status_code < 500, (r.status_code, r.text[:500])
    assert r.text.strip(), "a refusal without a message"


def _assert_complete(server: ServerProcess, pid: str) -> None:
    n = rows_of(server.data_dir, pid)
    assert n["participants"] == 1 and n["progress"] == 1 and n["phases"] >= 1, n


@FUZZ
@given(form=participant_forms())
def test_fuzz_new_participant_form(server: ServerProcess, admin: Any, form: dict[str, str]) -> None:
    pid = form.get("id", "").strip()
    # IDs are unique regardless of case: P1 refuses p1.
    existed = bool(pid) and pid.lower() in {x.lower() for x in participant_ids(server.data_dir)}
    r = admin.post("/admin/participants", data={**form, "csrf": admin.fuzz_csrf}, headers={"origin": "null"})
    event(f"status {r.status_code}")
    if r.status_code == 303:
        # Valid after all: stored exactly as sent.
        assert not existed
        row = stored(server.data_dir, pid)
        if form.get("assignment") == "manual":  # hand-set rows come without gaps, from trial 1
            kinds = [form.get(f"cond{i}_kind", "").strip() for i in (1, 2, 3)]
            assert all(kinds[: sum(map(bool, kinds))]), kinds
        else:
            assert not any(form.get(f"cond{i}_kind", "").strip() for i in (1, 2, 3))  # the rotation takes no hand-set row
        assert row is not None, form
        _assert_complete(server, pid)
        assert row["note"] == form.get("note", "").strip()
        assert row["age"] == (int(form["age"]) if form.get("age", "").strip() else None)
        if form.get("assignment") == "manual":
            kinds = [form.get(f"cond{i}_kind", "").strip() for i in (1, 2, 3)]
            conds = json.loads(row["conditions"])
            assert [c["kind"] for c in conds] == [{"model": "model", "RW": "rw"}[k] for k in kinds if k]
            for c in conds:
                assert c["psi"] is None or (math.isfinite(c["psi"]) and -1 < c["psi"] < 1)
                assert -1 <= c["c0"] <= 1 and -1 <= c["a0"] <= 1
        return
    _assert_clean_refusal(r)
    if r.status_code == 422:
        errors = field_errors(r.text)
        assert errors and all("Allowed:" in m for m in errors.values()), errors
        assert set(errors) <= set(FORM_FIELDS), errors
    elif r.status_code == 409:
        assert existed
    else:
        assert r.status_code == 413, (r.status_code, r.text[:300])  # only an oversize body is refused whole
    if pid and not existed:
        assert stored(server.data_dir, pid) is None  # nothing half-created


@FUZZ
@given(
    body=st.one_of(st.binary(max_size=3000), text.map(str.encode)),
    ctype=st.sampled_from(
        [
            "application/x-www-form-urlencoded",
            "multipart/form-data; boundary=x",
            "text/plain",
            "application/json",
            "",
            "application/x-www-form-urlencoded; charset=latin-1",
        ]
    ),
)
def test_fuzz_raw_bodies(server: ServerProcess, admin: Any, body: bytes, ctype: str) -> None:
    # The CSRF token first, so that the parser behind the check gets the garbage.
    payload = f"csrf={admin.fuzz_csrf}&".encode() + body
    r = admin.post("/admin/participants", content=payload, headers={"origin": "null", "content-type": ctype})
    event(f"status {r.status_code}")
    if r.status_code == 303:  # the bytes happened to form a valid participant
        pid = r.headers["location"].split("/")[3].split("?")[0]
        _assert_complete(server, pid)
        return
    _assert_clean_refusal(r)


json_scalar = st.one_of(
    st.none(), st.booleans(), st.integers(-(10**20), 10**20), st.floats(allow_nan=True, allow_infinity=True), text, st.sampled_from(ODD)
)
json_value = st.recursive(json_scalar, lambda inner: st.lists(inner, max_size=4) | st.dictionaries(text, inner, max_size=4), max_leaves=8)
API_FIELDS = ("id", "age", "gender", "note", "external_id", "conditions", "skip_familiarization", "skip_practice", "seed")
conditions = st.one_of(
    json_value,
    st.lists(st.sampled_from(["RW", "psi=0.001", "psi=0.01:c0=0.2:a0=-0.3", "psi=NaN", "psi=2", "psi=1e999", "psi=", "xx"]), max_size=4),
    st.lists(
        st.fixed_dictionaries(
            {"kind": st.sampled_from(["model", "rw", "x"])}, optional={"psi": json_scalar, "c0": json_scalar, "a0": json_scalar}
        ),
        max_size=4,
    ),
)


@st.composite
def api_docs(draw: st.DrawFn) -> dict[str, Any]:
    """A valid JSON participant with 0-3 fields replaced by hostile JSON or left out."""
    doc: dict[str, Any] = {
        "id": draw(ids),
        "age": draw(st.one_of(st.none(), st.integers(0, 120))),
        "note": draw(plain_text),
        "conditions": draw(
            st.one_of(st.none(), st.lists(st.sampled_from(["RW", "psi=0.001", "psi=0.01:c0=0.2:a0=-0.3"]), min_size=1, max_size=3))
        ),
        "skip_practice": draw(st.booleans()),
        "seed": draw(st.one_of(st.none(), st.integers(0, 2**63 - 1))),
    }
    for name in draw(st.lists(st.sampled_from(API_FIELDS), max_size=3, unique=True)):
        if draw(st.booleans()):
            doc[name] = draw(conditions if name == "conditions" else json_value)
        else:
            doc.pop(name, None)
    return doc


@FUZZ
@given(doc=api_docs(), extra=st.one_of(st.just({}), st.just({}), st.dictionaries(text, json_value, min_size=1, max_size=2)))
def test_fuzz_json_api(server: ServerProcess, doc: dict[str, Any], extra: dict[str, Any]) -> None:
    body = json.dumps({**doc, **extra}, allow_nan=True)  # NaN/Infinity literals on purpose
    pid = doc.get("id").strip() if isinstance(doc.get("id"), str) else None
    existed = bool(pid) and stored(server.data_dir, pid) is not None
    r = httpx.post(
        f"{server.base_url}/admin/api/participants",
        content=body,
        timeout=30,
        headers={"authorization": f"Bearer {server.admin_token}", "content-type": "application/json"},
    )
    event(f"status {r.status_code}")
    if r.status_code == 201:
        assert not existed
        _assert_complete(server, r.json()["id"])
        return
    _assert_clean_refusal(r)
    detail = r.json()["detail"]
    assert detail and (isinstance(detail, str) or all(d["message"] for d in detail))
    if pid and not existed:
        assert stored(server.data_dir, pid) is None


# The participant's own ID (as typed, with stray spaces, in the wrong case) comes up often,
# and two explicit examples withdraw for certain: in one random run only 14 of 120 draws sent
# the session's token from an allowed origin, none of them with the ID, so the success branch
# went untried; the test checks that it ran.
confirms = st.one_of(values, st.sampled_from(["F-keep", " F-keep ", "F-keep\n", "f-keep", "F-kee", "F-keep2"]))


def test_fuzz_withdraw_and_control_forms(server: ServerProcess, admin: Any) -> None:
    outcomes: Counter[int] = Counter()

    @FUZZ
    @given(
        confirm=confirms, csrf_token=st.one_of(st.none(), st.none(), values), origin=st.sampled_from(["null", None, "https://evil.example"])
    )
    @example(confirm="F-keep", csrf_token=None, origin=None)
    @example(confirm=" F-keep\n", csrf_token=None, origin="null")
    def one(confirm: str, csrf_token: str | None, origin: str | None) -> None:
        pid = "F-keep"
        if stored(server.data_dir, pid) is None:
            server.add_participant(pid)
        headers = {"origin": origin} if origin else {}
        data = {"confirm": confirm, "csrf": admin.fuzz_csrf if csrf_token is None else csrf_token}
        r = admin.post(f"/admin/participants/{pid}/withdraw", data=data, headers=headers)
        outcomes[r.status_code] += 1
        event(f"status {r.status_code}")
        if r.status_code == 303:
            assert confirm.strip() == pid and data["csrf"] == admin.fuzz_csrf and origin != "https://evil.example"
            assert stored(server.data_dir, pid) is None
            return
        _assert_clean_refusal(r)
        _assert_complete(server, pid)  # refused: every row still there
        r = admin.post(f"/admin/participants/{pid}/skip-task", data={"csrf": data["csrf"], "back": confirm}, headers=headers)
        assert r.status_code in (303, 403, 413), r.status_code
        if r.status_code == 303:
            assert r.headers["location"].startswith("/admin/") and "//" not in r.headers["location"]

    one()
    assert outcomes[303] > 0, f"no draw withdrew the participant: {dict(outcomes)}"
    assert sum(n for code, n in outcomes.items() if 400 <= code < 500) > 0, dict(outcomes)


@settings(max_examples=20, deadline=None)  # a wrong token costs 0.2 s by design
@given(token=st.one_of(values, st.just(ADMIN_TOKEN)), nxt=values)
def test_fuzz_login_form(server: ServerProcess, token: str, nxt: str) -> None:
    with httpx.Client(base_url=server.base_url, timeout=30) as c:
        r = c.post("/admin/login", data={"token": token, "next": nxt}, headers={"origin": "null"})
        if token.strip() == server.admin_token:
            assert r.status_code == 303 and r.headers["location"].startswith("/admin")
            return
        assert r.status_code in (401, 413, 422), r.status_code
        assert "hai_admin" not in r.headers.get("set-cookie", "")


def _assert_the_server_answers_and_the_database_is_sound(server: ServerProcess, admin: Any) -> None:
    """Run by the `admin` fixture once the module's tests are done."""
    assert httpx.get(server.base_url + "/healthz", timeout=10).status_code == 200
    pid = "F-after-" + uuid.uuid4().hex[:6]
    r = admin.post("/admin/participants", data={"id": pid, "csrf": admin.fuzz_csrf}, headers={"origin": "null"})
    assert r.status_code == 303
    _assert_complete(server, pid)
    assert consistency_problems(server.data_dir) == []
