"""The HTML report: one self-contained file, figures inline as base64 PNG."""

from __future__ import annotations

import base64
import html
from collections.abc import Mapping
from typing import Any

from experiments.analysis import fit_report

#: The paper's reported values (its Results section; docs/DATA.md), by condition string.
PAPER: dict[str, Any] = {
    "avoid": {
        "by_condition": {
            "psi=0.001": {"n": 11, "mean": 0.29, "sd": 0.04},
            "psi=0.005": {"n": 16, "mean": 0.22, "sd": 0.06},
            "psi=0.01": {"n": 14, "mean": 0.21, "sd": 0.06},
            "RW": {"n": 13, "mean": 0.20, "sd": 0.08},
        },
        "anova": {"F": 5.08, "df_between": 3, "df_within": 50, "cohens_f": 0.55, "p": "< 0.01"},
    },
    "movement": {
        "by_condition": {
            "psi=0.001": {"n": 11, "mean": 6.15, "sd": 2.23},
            "psi=0.005": {"n": 16, "mean": 7.04, "sd": 1.73},
            "psi=0.01": {"n": 14, "mean": 7.51, "sd": 1.55},
            "RW": {"n": 13, "mean": 23.29, "sd": 12.24},
        },
        "anova": {"F": 21.13, "df_between": 3, "df_within": 50, "cohens_f": 1.13, "p": "< 0.01"},
    },
    "bayes": {"psi=0.001": 0.962, "psi=0.005": 0.719, "psi=0.01": 0.368, "RW": 0.769},
}

CSS = """
body{font-family:system-ui,-apple-system,Segoe UI,Roboto,sans-serif;max-width:1100px;margin:2em auto;padding:0 1em;color:#222}
h1{font-size:1.5em}h2{font-size:1.2em;margin-top:2em;border-bottom:1px solid #ddd}
table{border-collapse:collapse;margin:.6em 0;font-size:.9em}td,th{border:1px solid #ccc;padding:.25em .6em;text-align:right}
th{background:#f3f3f3}td.l,th.l{text-align:left}.paper{color:#666;font-style:italic}
.warnbox{background:#fff4e0;border:2px solid #e0a030;border-radius:6px;padding:.6em 1em;margin:1em 0;color:#5a3a00}.ok{color:#1d6b3a}
img{max-width:100%;border:1px solid #eee;margin:.5em 0}h3{font-size:1.05em;margin-top:1.5em}.warn{color:#a15c00}.note{color:#555;font-size:.9em}code{background:#f5f5f5;padding:0 .2em}
"""


def _f(x: Any, digits: int = 3) -> str:
    if x is None:
        return "–"
    if isinstance(x, str):
        return html.escape(x)
    if isinstance(x, bool):
        return "yes" if x else "no"
    if isinstance(x, int):
        return str(x)
    ax = abs(x)
    if ax != 0 and (ax < 10**-digits or ax >= 1e5):
        return f"{x:.{digits}g}"
    return f"{x:.{digits}f}"


def _p(x: Any) -> str:
    if x is None:
        return "–"
    if isinstance(x, str):
        return html.escape(x)
    return "&lt; 0.001" if x < 0.001 else f"{x:.3f}"


def _table(head: list[str], rows: list[list[str]], left: int = 1) -> str:
    th = "".join(f'<th class="{"l" if i < left else ""}">{h}</th>' for i, h in enumerate(head))
    body = "".join("<tr>" + "".join(f'<td class="{"l" if i < left else ""}">{c}</td>' for i, c in enumerate(r)) + "</tr>" for r in rows)
    return f"<table><tr>{th}</tr>{body}</table>"


def _img(png: bytes, alt: str) -> str:
    return f'<img alt="{html.escape(alt)}" src="data:image/png;base64,{base64.b64encode(png).decode("ascii")}">'


def _measure_section(title: str, res: Mapping[str, Any], paper: Mapping[str, Any] | None, unit: str) -> str:
    """By-condition table, ANOVA and Tukey of one per-trial measure; the paper's values beside
    ours when ``paper`` is given."""
    rows = []
    for cond, s in res["by_condition"].items():
        p = paper["by_condition"].get(cond) if paper else None
        rows.append(
            [html.escape(cond), _f(s["n"]), _f(s["mean"]), _f(s["sd"])]
            + (([f'<span class="paper">{p["n"]}</span>', f'<span class="paper">{p["mean"]:.2f}</span>', f'<span class="paper">{p["sd"]:.2f}</span>'] if p else ["", "", ""]) if paper else [])
        )  # fmt: skip
    a = res["anova"]
    out = [f"<h2>{html.escape(title)}</h2>" if paper else f"<h3>{html.escape(title)}</h3>"]
    out.append(_table(["condition", "n", f"mean {unit}", "SD"] + (["paper n", "paper mean", "paper SD"] if paper else []), rows))
    anova_rows = [["ours" if paper else "", _f(a["F"], 2), f"({a['df_between']}, {a['df_within']})", _p(a["p"]), _f(a["cohens_f"], 2)]]
    if paper:
        pa = paper["anova"]
        anova_rows.append(
            [
                '<span class="paper">paper</span>',
                _f(pa["F"], 2),
                f"({pa['df_between']}, {pa['df_within']})",
                _p(pa["p"]),
                _f(pa["cohens_f"], 2),
            ]
        )
    out.append(_table(["", "F", "df", "p", "Cohen's f"], anova_rows))
    if a.get("note"):
        out.append(f'<p class="note">{html.escape(a["note"])}</p>')
    if res["tukey"]:
        out.append("<p>Tukey HSD, all pairs (diff = mean(b) − mean(a)):</p>")
        out.append(
            _table(
                ["a", "b", "diff", "95 % CI", "p adj."],
                [
                    [html.escape(t["a"]), html.escape(t["b"]), _f(t["diff"]), f"[{_f(t['ci_low'])}, {_f(t['ci_high'])}]", _p(t["p_adj"])]
                    for t in res["tukey"]
                ],
                left=2,
            )
        )
    return "\n".join(out)


def _mixed_block(mx: Mapping[str, Any]) -> list[str]:
    parts = [
        f"<p class='note'><code>{html.escape(mx['formula'])}</code>, REML, reference {html.escape(str(mx.get('reference')))}; "
        f"{mx['n_obs']} tasks, {mx['n_groups']} participants; converged: {_f(mx.get('converged'))}.</p>"
    ]
    if "coefficients" in mx:
        parts.append(
            _table(
                ["term", "estimate", "SE", "95 % CI", "p"],
                [
                    [html.escape(k), _f(c["estimate"], 4), _f(c["se"], 4), f"[{_f(c['ci_low'], 4)}, {_f(c['ci_high'], 4)}]", _p(c["p"])]
                    for k, c in mx["coefficients"].items()
                ],
            )
        )
        parts.append(
            f"<p class='note'>participant variance {_f(mx['group_variance'], 5)}, residual variance {_f(mx['residual_variance'], 5)}.</p>"
        )
    if mx.get("error"):
        parts.append(f"<p class='note'>Not fitted: {html.escape(mx['error'])}</p>")
    for w in mx.get("warnings", []):
        parts.append(f"<p class='note'>statsmodels: {html.escape(w)}</p>")
    return parts


def _navigation_section(nav: Mapping[str, Any], conditions: list[str]) -> str:
    out = ['<section id="navigation"><h2>Social-navigation metrics (per-trial means)</h2>']
    out.append(
        "<p class='note'>Each trial's mean over its analysed tasks (pole and object; docs/DATA.md defines every metric). "
        "Cells: mean (SD) over trials, n trials. Distances are centre to centre; zone shares are cumulative "
        "(share_personal includes the intimate zone).</p>"
    )
    rows = []
    for m in nav["metrics"]:
        unit = nav["units"].get(m, "")
        cells = []
        for c in conditions:
            s = nav["by_condition"].get(m, {}).get(c)
            cells.append("–" if not s or s["mean"] is None else f"{_f(s['mean'])} ({_f(s['sd'])}), {s['n']}")
        rows.append([f"<code>{m}</code>" + (f" [{html.escape(unit)}]" if unit else "")] + cells)
    out.append(_table(["metric"] + [html.escape(c) for c in conditions], rows))
    if not nav["selected"]:
        out.append("<p class='note'>No metric selected for tests (<code>hai analyze --metrics min_distance,share_personal</code>).</p>")
    for m, res in nav["tests"].items():
        unit = nav["units"].get(m, "")
        out.append(_measure_section(f"{m} (per-trial mean)", res, None, f"[{unit}]" if unit else ""))
        out.append(f"<p>Mixed model of per-task <code>{m}</code>:</p>")
        out += _mixed_block(res["mixed"])
    out.append("</section>")
    return "\n".join(out)


def _questionnaire_section(q: Mapping[str, Any], conditions: list[str]) -> str:
    out = ['<section id="questionnaire"><h2>Questionnaire</h2>']
    out.append(_items_block(q.get("items", {}), conditions))
    if not q["subscales"]:
        out.append(f"<p class='note'>{q['n_submissions']} submissions; no instrument with subscales was answered.</p></section>")
        return "\n".join(out)
    out.append(
        f"<p class='note'>{q['n_submissions']} submissions; instruments: {html.escape(', '.join(q['instruments']))}. "
        f"Subscale score: mean (SD), n. Cronbach's α with its 95 % CI (pingouin), over complete submissions; "
        f"{html.escape(q['note'])}.</p>"
    )
    rows = []
    for sid, by in q["subscales"].items():
        rel = q["reliability"].get(sid, {})
        cells = [("–" if c not in by else f"{_f(by[c]['mean'], 2)} ({_f(by[c]['sd'], 2)}), {by[c]['n']}") for c in conditions]
        alpha = "–" if rel.get("alpha") is None else f"{_f(rel['alpha'], 2)} [{_f(rel['ci_low'], 2)}, {_f(rel['ci_high'], 2)}]"
        warn = rel.get("warning", "")
        rows.append(
            [f"<code>{html.escape(sid)}</code>"]
            + cells
            + [alpha, _f(rel.get("n")), f'<span class="warn">{html.escape(warn)}</span>' if warn else ""]
        )
    out.append(_table(["subscale"] + [html.escape(c) for c in conditions] + ["α [95 % CI]", "n (α)", ""], rows))
    out.append("</section>")
    return "\n".join(out)


def _warnings_box(warnings: list[Mapping[str, str]]) -> str:
    if not warnings:
        return "<p class='ok'>No warnings: the sampler's diagnostics and the data's quality counts are within their limits.</p>"
    items = "".join(f"<li>{html.escape(w['message'])}</li>" for w in warnings)
    return f"<div class='warnbox' role='alert'><strong>{len(warnings)} warning(s) — read before the numbers:</strong><ul>{items}</ul></div>"


def _items_block(items: Mapping[str, Any], conditions: list[str]) -> str:
    """Each numeric item by condition with the measures' tests (one answer per trial)."""
    if not items:
        return ""
    rows = []
    for item, res in items.items():
        by = res["by_condition"]
        cells = [("–" if c not in by else f"{_f(by[c]['mean'], 2)} ({_f(by[c]['sd'], 2)}), {by[c]['n']}") for c in conditions]
        a = res["anova"]
        rows.append(
            [f"<code>{html.escape(item)}</code>"]
            + cells
            + [f"{_f(a['F'], 2)} ({a['df_between']}, {a['df_within']})", _p(a["p"]), _f(a["cohens_f"], 2)]
        )
    return (
        "<h3>Items by condition</h3>"
        + _table(["item"] + [html.escape(c) for c in conditions] + ["F (df)", "p", "Cohen's f"], rows)
        + (
            "<p class='note'>Mean (SD), n per condition; one-way ANOVA over trials as for a_void (Tukey HSD and the mixed model "
            "with a random intercept per participant are in results.json, <code>questionnaire.items</code>).</p>"
        )
    )


def _provenance_section(pv: Mapping[str, Any]) -> str:
    libs = ", ".join(f"{html.escape(k)} {html.escape(str(v))}" for k, v in pv["versions"].items() if v)
    return (
        "<h2>Provenance</h2><p class='note'>Command: <code>" + html.escape(pv["command"]) + "</code><br>"
        f"Python {html.escape(pv['python'])} on {html.escape(pv['platform'])}<br>Libraries: {libs}</p>"
    )


def _model_block(title: str, mx: Mapping[str, Any]) -> list[str]:
    out = [
        f"<h3>{html.escape(title)}</h3>",
        f"<p class='note'><code>{html.escape(mx['formula'])}</code>, REML (statsmodels), reference "
        f"{html.escape(str(mx.get('reference')))}; {mx['n_obs']} {mx['unit']}s; converged: {_f(mx.get('converged'))}.</p>",
    ]
    if mx.get("error"):
        return out + [f"<p class='note'>Not fitted: {html.escape(mx['error'])}</p>"]
    if "levels" in mx:
        lv = mx["levels"]
        out.append(
            "<p class='note'>"
            + "; ".join(f"{html.escape(k)}: {v['n']} groups, variance {_f(v.get('variance'), 5)}" for k, v in lv.items())
            + f"; residual variance {_f(mx['residual_variance'], 5)}.</p>"
        )
    else:
        out.append(
            f"<p class='note'>{mx['n_groups']} participants; participant variance {_f(mx['participant_variance'], 5)}, residual "
            f"{_f(mx['residual_variance'], 5)}, ICC {_f(mx.get('icc'), 2)}.</p>"
        )
    om = mx["omnibus"]
    out.append(
        f"<p>Condition effect: Wald F({om['df_num']}, {om['df_den']}) = {_f(om['F'], 2)}, p {_p(om['p'])}. Pairs, diff = mean(b) − mean(a), "
        "Wald t tests (between-within df), Holm-adjusted:</p>"
    )
    out.append(_table(["a", "b", "diff", "SE", "95 % CI", "p adj. (Holm)"],
                      [[html.escape(t["a"]), html.escape(t["b"]), _f(t["diff"]), _f(t["se"], 4), f"[{_f(t['ci_low'])}, {_f(t['ci_high'])}]", _p(t["p_adj"])]
                       for t in mx["pairs"]], left=2))  # fmt: skip
    out += [f"<p class='note'>statsmodels: {html.escape(w)}</p>" for w in mx.get("warnings", [])]
    return out


def _repeated_section(rm: Mapping[str, Any]) -> str:
    """Per-trial and per-task mixed models, the participant-level Bayesian model, and where they disagree with the paper's."""
    out = [
        '<section id="repeated"><h2>Repeated measures: models with the participant (and trial) as levels</h2>',
        "<p class='note'>The paper's ANOVA, Tukey HSD and Bayesian model above treat each trial as independent, yet a "
        "participant does 1–3 trials and a trial holds up to 8 pole tasks. These models keep the paper's fixed effects and add "
        "those levels (docs/DATA.md, \"Repeated measures\"). Tests use between-within degrees of freedom (SAS's DDFM=BW), not the normal's, which would be liberal with 23 participants.</p>",
    ]
    dis = rm.get("disagreements", [])
    if dis:
        out.append(
            "<div class='warnbox'><strong>Where the paper's analysis and the repeated-measures models disagree (at 0.05; "
            "for the Bayesian model, P(μ1 &gt; 0) on either side of 0.95):</strong><ul>"
            + "".join(f"<li>{html.escape(d)}</li>" for d in dis)
            + "</ul></div>"
        )
    else:
        out.append(
            "<p class='ok'>The paper's analysis and the repeated-measures models reach the same conclusions at 0.05 "
            "(and on the same side of P(μ1 &gt; 0) = 0.95).</p>"
        )
    out += _model_block("a_void, per-trial mean, with a participant intercept", rm["avoid"])
    out += _model_block("Movement to the object, per-trial mean, with a participant intercept", rm["movement"])
    out += _model_block("a_void per task, with participant and participant:trial levels", rm["task"])
    b, mc = rm.get("bayes", {}), rm.get("bayes_mcmc", {})
    if b:
        out.append("<h3>Bayesian regression with a participant level, trial order and each condition's spreads</h3>")
        gam = mc.get("gamma_mean", {}).get("order")
        out.append(
            f"<p class='note'>The paper's model plus a participant intercept (σ_p mean {_f(mc.get('sigma_p_mean'), 4)}) and "
            f"trial order (coefficient per trial, mean {_f(gam, 4)}), each condition with its own σ0, σ1, σ2 "
            f"(the paper's share them: a noisier condition's μ1 then comes out too sure); R-hat max {_f(mc.get('rhat_max'))}, "
            f"divergences {_f(mc.get('divergences'))}.</p>"
        )
        out.append(_table(["condition", "P(μ1 > 0)", "μ1 mean", "μ1 95 %"],
                          [[html.escape(c), f"{100 * s['p_mu1_positive']:.1f} %", _f(s["mu1_mean"], 4), f"[{_f(s['mu1_q025'], 4)}, {_f(s['mu1_q975'], 4)}]"]
                           for c, s in b.items()]))  # fmt: skip
    out.append("</section>")
    return "\n".join(out)


def render(results: Mapping[str, Any], figures: Mapping[str, bytes]) -> str:
    """The report as one HTML string. ``figures`` maps a name to PNG bytes."""
    r = results
    inc = r["inclusion"]
    mc = r["mcmc"]
    parts = [
        "<!doctype html><html><head><meta charset='utf-8'><title>hai analyze report</title>",
        f"<style>{CSS}</style></head><body>",
        "<h1>Analysis report: spatial human-agent interaction with consideration ψ</h1>",
        f"<p class='note'>Export <code>{html.escape(str(r['input']['export_dir']))}</code>, config hash "
        f"<code>{html.escape(str(r['input']['config_hash'])[:16])}…</code>, software {html.escape(str(r['input']['software_version']))}. "
        f"Analysis wall time {r['timing']['total_seconds']:.1f} s (Bayesian model: compilation {mc['compile_seconds']:.1f} s, "
        f"sampling {mc['sample_seconds']:.1f} s).</p>",
        _warnings_box(r.get("warnings", [])),
        "<h2>Data</h2>",
        _table(
            ["", "count"],
            [
                ["trials in the export (phase trial)", _f(inc["n_trials_in_export"])],
                ["trials analysed (status done)", _f(inc["n_trials_analysed"])],
                ["trials left out (status aborted / running)", _f(inc["n_trials_not_done"])],
                ["tasks not reached (skipped / aborted), left out", _f(inc["n_tasks_not_reached"])],
                ["<b>interrupted tasks (paused and resumed)</b>", _f(inc["n_tasks_interrupted"])],
                ["&nbsp;&nbsp;of which pole tasks", _f(inc["n_pole_interrupted"])],
                ["&nbsp;&nbsp;of which object tasks", _f(inc["n_object_interrupted"])],
                ["interrupted tasks left out (--exclude-interrupted)", "yes" if inc["exclude_interrupted"] else "no (kept)"],
                ["pole tasks analysed / object tasks analysed", f"{inc['n_pole_tasks']} / {inc['n_object_tasks']}"],
            ],
        ),
    ]
    if "trajectories" in figures:
        parts.append("<h2>Example trajectories</h2>" + _img(figures["trajectories"], "example trajectories"))
    parts.append(_measure_section("a_void of pole tasks (per-trial mean): the paper's ANOVA and Tukey HSD", r["avoid"], PAPER["avoid"], ""))
    if "avoid" in figures:
        parts.append(_img(figures["avoid"], "a_void per condition"))
    parts.append(
        _measure_section(
            "Movement to the object (per-trial mean, metres): the paper's ANOVA and Tukey HSD", r["movement"], PAPER["movement"], "[m]"
        )
    )
    if "movement" in figures:
        parts.append(_img(figures["movement"], "movement per condition"))

    parts.append("<h2>The paper's Bayesian hierarchical regression of a_void on the movement index (Eq. 8–10)</h2>")
    parts.append(
        f"<p class='note'>{mc['sampler']} NUTS, {mc['chains']} chains × {mc['iter']} iterations incl. {mc['warmup']} warm-up "
        f"= {mc['draws']} draws kept; seed {mc['seed']}; divergences {_f(mc['divergences'])}; "
        f"R-hat max {_f(mc['rhat_max'])}, bulk ESS min {_f(mc['ess_bulk_min'], 0)} over μ0, μ1. "
        f"{mc['n_obs']} pole tasks from {mc['n_trials']} trials.</p>"
    )
    rows = []
    for cond, s in r["bayes"].items():
        pp = PAPER["bayes"].get(cond)
        rows.append(
            [
                html.escape(cond),
                f"{100 * s['p_mu1_positive']:.1f} %",
                f'<span class="paper">{100 * pp:.1f} %</span>' if pp is not None else "",
                _f(s["mu1_mean"], 4),
                f"[{_f(s['mu1_q10'], 4)}, {_f(s['mu1_q90'], 4)}]",
                f"[{_f(s['mu1_q025'], 4)}, {_f(s['mu1_q975'], 4)}]",
                _f(s["mu0_mean"]),
                f"[{_f(s['mu0_q10'])}, {_f(s['mu0_q90'])}]",
                f"[{_f(s['mu0_q025'])}, {_f(s['mu0_q975'])}]",
                _f(s["rhat_max"]),
                _f(s["ess_min"], 0),
            ]
        )
    parts.append(
        _table(["condition", "P(μ1 > 0)", "paper", "μ1 mean", "μ1 80 %", "μ1 95 %", "μ0 mean", "μ0 80 %", "μ0 95 %", "R-hat", "ESS"], rows)
    )
    for name, alt in (("avoid_index", "a_void against movement index"), ("posterior", "posterior intervals")):
        if name in figures:
            parts.append(_img(figures[name], alt))

    mx = r["mixed"]
    parts.append("<h2>Robustness: linear mixed model of per-task a_void (participant level only)</h2>")
    parts += _mixed_block(mx)
    if "repeated" in r:
        parts.append(_repeated_section(r["repeated"]))
    if "navigation" in r:
        parts.append(_navigation_section(r["navigation"], list(r["conditions"])))
    if "questionnaire" in r:
        parts.append(_questionnaire_section(r["questionnaire"], list(r["conditions"])))
    if "fits" in r:
        parts.append(fit_report.section(r["fits"]))
    if "provenance" in r:
        parts.append(_provenance_section(r["provenance"]))
    parts.append(
        "<p class='note'>Paper values (Sakamoto &amp; Takeuchi) are shown in grey italics for reference; "
        "they come from 23 human participants in VR, ours from this export.</p></body></html>"
    )
    return "\n".join(parts)
