"""Power planning on the monitor: the figures are statsmodels' own for the participants' accuracies,
shown on the study page and in its JSON, and bad input gets a message, never a 500."""

from __future__ import annotations

import csv
import io
import math
import re
import statistics
from collections.abc import Iterator
from pathlib import Path

import pytest
from fastapi.testclient import TestClient
from sqlalchemy import select, update
from statsmodels.stats.power import TTestIndPower

from app.researcher.power_planning import (
    MAX_PER_GROUP,
    Msg,
    NotEnoughData,
    PowerInputError,
    integrated_power,
    parse_request,
    plan,
    power_of,
)
from app.storage.models import Answer, Condition, Participant
from tests.app.flow import Person
from tests.app.research_env import roomy
from tests.app.researcher_client import sign_in
from tests.app.study_env import Env

CONDITIONS = ("scripted_pd", "naive")
# Planted per-participant accuracies (2 scored videos each: 0, 0.5 or 1).
PLANTED = {"scripted_pd": [1.0, 1.0, 0.5, 0.5, 1.0], "naive": [0.5, 0.0, 0.0, 0.5]}


def expected(values_a: list[float], values_b: list[float], difference: float) -> tuple[float, int, float]:
    """Cohen's d, participants per condition and power now, straight from statsmodels."""
    n_a, n_b = len(values_a), len(values_b)
    pooled = math.sqrt(((n_a - 1) * statistics.variance(values_a)
                        + (n_b - 1) * statistics.variance(values_b)) / (n_a + n_b - 2))
    d = difference / pooled
    analysis = TTestIndPower()
    n = math.ceil(analysis.solve_power(effect_size=d, power=0.8, alpha=0.05, ratio=1.0))
    now = analysis.power(effect_size=d, nobs1=n_a, alpha=0.05, ratio=n_b / n_a)
    return d, max(n, 2), float(now)


@pytest.mark.parametrize(("values_a", "values_b", "typed"), [
    ([0.9, 0.8, 0.7, 0.85, 0.95], [0.6, 0.7, 0.5, 0.65], 0.10),
    ([0.50, 0.55, 0.40, 0.45, 0.60, 0.52], [0.48, 0.50, 0.44, 0.55, 0.47, 0.49], 0.03),
    ([0.2, 0.35, 0.3, 0.5], [0.6, 0.45, 0.7], 0.5),
])
def test_plan_is_statsmodels_own(values_a: list[float], values_b: list[float], typed: float) -> None:
    result = plan("a", values_a, "b", values_b, typed)
    assert (result.n_a, result.n_b) == (len(values_a), len(values_b))
    assert result.mean_a == pytest.approx(statistics.fmean(values_a))
    assert result.sd_b == pytest.approx(statistics.stdev(values_b))
    observed = abs(statistics.fmean(values_a) - statistics.fmean(values_b))
    for target, difference in ((result.observed, observed), (result.typed, typed)):
        d, n, now = expected(values_a, values_b, difference)
        assert target.difference == pytest.approx(difference)
        assert target.effect_size == pytest.approx(d, rel=1e-12)
        assert target.n_per_condition == n
        assert target.power_now == pytest.approx(now, rel=1e-9)
        # n is the smallest whole number that reaches 80 %.
        power = TTestIndPower().power
        assert power(effect_size=d, nobs1=n, alpha=0.05, ratio=1.0) >= 0.8
        if n > 2:
            assert power(effect_size=d, nobs1=n - 1, alpha=0.05, ratio=1.0) < 0.8


def test_power_where_statsmodels_gives_nan() -> None:
    # scipy's noncentral t gives nan far above the root; the integral used there instead is the
    # same probability where statsmodels has a figure ...
    for d, n_a, n_b in ((3.0, 2, 2), (0.5, 30, 25), (1.0, 5, 7), (5.0, 2, 3), (0.05, 400, 400)):
        own = TTestIndPower().power(effect_size=d, nobs1=n_a, alpha=0.05, ratio=n_b / n_a)
        assert integrated_power(d, n_a, n_b) == pytest.approx(own, abs=1e-7)
        assert power_of(d, n_a, n_b) == own
    # ... and a figure, all but 1, where it has none.
    assert math.isnan(TTestIndPower().power(effect_size=12.0, nobs1=2, alpha=0.05, ratio=1.0))
    assert 0.99 < power_of(12.0, 2, 2) <= 1.0


def test_plan_edges() -> None:
    # A difference far above the spread: two per condition already suffice.
    assert plan("a", [0.0, 0.1], "b", [1.0, 0.9], 0.99).typed.n_per_condition == 2
    # One too small to detect with any study says so instead of a number.
    tiny = plan("a", [0.0, 1.0], "b", [0.5, 0.5], 1e-6).typed
    assert tiny.n_per_condition is None and tiny.note == Msg.TOO_SMALL.format(max=MAX_PER_GROUP)
    # Equal observed accuracies: no observed target, a note; the typed one still planned.
    equal = plan("a", [0.5, 1.0], "b", [1.0, 0.5], 0.2)
    assert equal.observed is None and equal.note == Msg.ZERO_DIFFERENCE
    assert equal.typed.n_per_condition == expected([0.5, 1.0], [1.0, 0.5], 0.2)[1]
    with pytest.raises(NotEnoughData, match="naive has 1 completed participant"):
        plan("pd", [0.5, 1.0], "naive", [0.5], None)
    with pytest.raises(NotEnoughData, match="pooled SD"):
        plan("pd", [0.5, 0.5], "naive", [1.0, 1.0], None)


@pytest.mark.parametrize(("a", "b", "difference", "message"), [
    ("oracle", "naive", "", Msg.UNKNOWN.format(which="The first", name="oracle",
                                              choices="scripted_pd, naive")),
    ("naive", "naive", "", Msg.SAME.format(name="naive")),
    ("naive", "zheng", "10", Msg.UNKNOWN.format(which="The second", name="zheng",
                                               choices="scripted_pd, naive")),
    ("", "", "ten", Msg.NOT_NUMBER.format(value="ten")),
    ("", "", "0", Msg.OUT_OF_RANGE.format(value="0")),
    ("", "", "-5", Msg.OUT_OF_RANGE.format(value="-5")),
    ("", "", "100", Msg.OUT_OF_RANGE.format(value="100")),
    ("", "", "nan", Msg.OUT_OF_RANGE.format(value="nan")),
    ("", "", "inf", Msg.OUT_OF_RANGE.format(value="inf")),
])
def test_bad_requests_say_what_is_wrong(a: str, b: str, difference: str, message: str) -> None:
    with pytest.raises(PowerInputError) as caught:
        parse_request(CONDITIONS, a, b, difference)
    assert str(caught.value) == message


def test_request_defaults() -> None:
    got = parse_request(CONDITIONS, None, None, " 12.5 % ")
    assert (got.a, got.b, got.difference) == ("scripted_pd", "naive", 0.125)
    assert parse_request(CONDITIONS, "naive", "scripted_pd", "").difference is None
    # One condition chosen: compared with the first other one.
    assert parse_request(CONDITIONS, "naive", None, None).b == "scripted_pd"
    with pytest.raises(PowerInputError, match="one condition only"):
        parse_request(("naive",), None, None, None)


# ------------------------------------------------------------------------------ on the site

@pytest.fixture
def roomy_env(tmp_path: Path, sqlite_url: str, fake_set: Path) -> Iterator[Env]:
    with roomy(tmp_path, sqlite_url, fake_set) as built:
        yield built


def plant(env: Env) -> None:
    """Complete enough participants and set their scored answers to the PLANTED accuracies."""
    app = env.client.app
    for _ in range(sum(len(v) for v in PLANTED.values()) + 1):
        p = Person(app)
        p.begin()
        p.play_all()
        assert p.questionnaire().status_code == 303
    Person(app).begin()  # in progress: not in the plan
    with env.db.write() as session:
        people = session.execute(
            select(Participant.id, Condition.algorithm)
            .join(Condition, Participant.condition_id == Condition.id)
            .where(Participant.status == "completed").order_by(Participant.id)).all()
        seen = {c: 0 for c in PLANTED}
        for pid, condition in people:
            index = seen[condition]
            seen[condition] += 1
            answers = session.scalars(select(Answer.id).where(
                Answer.participant_id == pid, Answer.is_demo.is_(False)).order_by(Answer.id)).all()
            assert len(answers) == 2
            if index >= len(PLANTED[condition]):  # one extra participant: withdraw it from the plan
                session.execute(update(Participant).where(Participant.id == pid)
                                .values(status="in_progress"))
                continue
            right = round(PLANTED[condition][index] * 2)
            for k, answer_id in enumerate(answers):
                session.execute(update(Answer).where(Answer.id == answer_id)
                                .values(correct=k < right, score=80 if k < right else 0))
        assert all(seen[c] >= len(PLANTED[c]) for c in PLANTED), seen


def power_cells(page: str) -> dict[str, dict[str, str]]:
    body = page.split('id="power-table"', 1)[1].split("</table>", 1)[0]
    rows = re.findall(r'<tr data-target="(\w+)">(.*?)</tr>', body, re.S)
    return {kind: dict(re.findall(r'data-power="(\w+)">(.*?)</td>', cells, re.S))
            for kind, cells in rows}


def test_monitor_and_json_show_the_plan(roomy_env: Env) -> None:
    plant(roomy_env)
    client = TestClient(roomy_env.client.app, raise_server_exceptions=False)
    assert sign_in(client, "test-researcher-token").status_code == 303
    people = list(csv.DictReader(io.StringIO(
        client.get("/researcher/studies/test-study/export/participants.csv").text)))
    # The export's own per-participant accuracies are the planted ones.
    acc = {c: sorted(float(p["accuracy"]) for p in people
                     if p["condition"] == c and p["stored_status"] == "completed") for c in PLANTED}
    assert acc == {c: sorted(v) for c, v in PLANTED.items()}
    a, b = PLANTED["scripted_pd"], PLANTED["naive"]
    observed = statistics.fmean(a) - statistics.fmean(b)

    page = client.get("/researcher/studies/test-study", params={"difference": "25"})
    assert page.status_code == 200
    assert "two-sample t-test" in page.text and "unit is the participant" in page.text
    # The form shows the choice again (the page refreshes itself with the same query).
    form = page.text.split('id="power-form"', 1)[1].split("</form>", 1)[0]
    assert re.findall(r'<option value="(\w+)" selected>', form) == ["scripted_pd", "naive"]
    assert 'name="difference" ' in form and 'value="25"' in form
    cells = power_cells(page.text)
    for kind, difference in (("observed", observed), ("typed", 0.25)):
        d, n, now = expected(a, b, difference)
        assert cells[kind]["n"] == str(n)
        assert cells[kind]["effect_size"] == f"{d:.3f}"
        assert cells[kind]["power_now"] == f"{now * 100:.1f} %"
        assert cells[kind]["difference"] == f"{difference * 100:.1f} points"

    api = client.get("/researcher/api/studies/test-study/power",
                     params={"a": "naive", "b": "scripted_pd", "difference": "25"})
    assert api.status_code == 200
    body = api.json()
    assert (body["a"], body["b"], body["unit"]) == ("naive", "scripted_pd", "participant")
    assert (body["plan"]["n_a"], body["plan"]["n_b"]) == (len(b), len(a))
    for kind, difference in (("observed", observed), ("typed", 0.25)):
        d, n, _ = expected(b, a, difference)
        now = TTestIndPower().power(effect_size=d, nobs1=len(b), alpha=0.05, ratio=len(a) / len(b))
        assert body["plan"][kind]["n_per_condition"] == n
        assert body["plan"][kind]["effect_size"] == pytest.approx(d)
        assert body["plan"][kind]["power_now"] == pytest.approx(now)


def test_bad_input_on_the_site_is_a_message(roomy_env: Env) -> None:
    client = TestClient(roomy_env.client.app, raise_server_exceptions=False)
    assert sign_in(client, "test-researcher-token").status_code == 303
    page_url, api_url = "/researcher/studies/test-study", "/researcher/api/studies/test-study/power"
    # Nobody yet: the page and the JSON say why there is no plan (not an error of the researcher).
    empty = client.get(page_url)
    assert empty.status_code == 200 and 'id="power-table"' not in empty.text
    assert Msg.FEW_PARTICIPANTS.format(name="scripted_pd", n=0) in empty.text
    assert client.get(api_url).json()["plan"] is None
    for params, message, shown in (
            ({"difference": "lots"}, Msg.NOT_NUMBER.format(value="lots"), "&#39;lots&#39; is not a number"),
            ({"a": "naive", "b": "naive"}, Msg.SAME.format(name="naive"), "Choose two different"),
            ({"a": "<b>x</b>"}, Msg.UNKNOWN.format(which="The first", name="<b>x</b>",
                                                  choices="scripted_pd, naive"),
             "condition &#39;&lt;b&gt;x&lt;/b&gt;&#39; is not a condition of this study")):
        page = client.get(page_url, params=params)
        assert page.status_code == 422, params
        assert 'id="power-message"' in page.text and shown in page.text, params
        assert "<b>x</b>" not in page.text
        assert 'id="status-table"' in page.text  # the rest of the monitor is still there
        api = client.get(api_url, params=params)
        assert api.status_code == 422 and api.json()["detail"] == message
    too_long = client.get(api_url, params={"difference": "1" * 500})
    assert too_long.status_code == 422 and "difference" in too_long.json()["detail"]
    assert client.get(page_url, params={"difference": "1" * 500}).status_code == 422
    assert client.get("/researcher/api/studies/no-such-study/power").status_code == 404
    # Without the sign-in: refused, in JSON.
    stranger = TestClient(roomy_env.client.app, raise_server_exceptions=False)
    refused = stranger.get(api_url)
    assert refused.status_code == 401 and "sign-in" in refused.json()["detail"]
