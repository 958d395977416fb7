"""The page: Bokeh widgets and plots of one browser tab, wired to the engine in the worker.

Every change of a slider, field or choice makes a new :class:`~ehss.app.engine.PageState`;
the page sends it to the evaluation worker unless a run is in flight, in which case it keeps
only the newest state and sends that once the run in flight is back (moves coalesce: at
most one evaluation runs and at most one waits). Typed values are checked first; a refused
one leaves the state as it was and the reason is shown (docs/app.md).
"""

from __future__ import annotations

import dataclasses
import math
from functools import partial

import numpy as np
from bokeh.layouts import column, row
from bokeh.models import (
    Button,
    Checkbox,
    ColumnDataSource,
    CustomJSTickFormatter,
    Div,
    Range1d,
    Select,
    Slider,
    TextInput,
)
from bokeh.plotting import figure

from .engine import METRIC_UNITS

__all__ = ["Page"]

_BAND_COLOR = "#9ecae1"
_HEAD, _BODY = 0.84, 0.725  # rows of the info panel [1 of its height]
_LOG_FORMAT = "return Math.pow(10, tick).toPrecision(4)"  # a log slider holds log10(value)


def _fmt(v) -> str:
    if v is None or (isinstance(v, float) and math.isnan(v)):
        return "-"
    return f"{v:.6g}"


def _span(arrays, pad: float = 0.05) -> dict:
    """``start``/``end`` of a y range holding every finite value of ``arrays``."""
    vals = [np.asarray(a, dtype=float) for a in arrays if a is not None and len(a)]
    vals = np.concatenate(vals) if vals else np.zeros(1)
    vals = vals[np.isfinite(vals)]
    lo, hi = (float(vals.min()), float(vals.max())) if vals.size else (-1.0, 1.0)
    d = (hi - lo) * pad or max(abs(hi), 1e-12) * pad
    return {"start": lo - d, "end": hi + d}


def _bare(f) -> None:
    """No axes, grid or outline: a figure used as a canvas for text and bars."""
    f.axis.visible = False
    f.grid.visible = False
    f.outline_line_color = None


def _fig(title, y_label, x_range=None, **kw):
    opts = dict(height=210, width=520, title=title, tools="pan,wheel_zoom,box_zoom,reset,save",
                toolbar_location="right", **kw)  # fmt: skip
    if x_range is not None:
        opts["x_range"] = x_range
    f = figure(**opts)
    f.yaxis.axis_label = y_label
    return f


class Page:
    """One browser session's page (the document ``doc``)."""

    def __init__(self, doc, engine, evaluator, *, out_dir: str = "ehss-app"):
        self.doc = doc
        self.engine = engine
        self.evaluator = evaluator
        self.state = engine.initial_state()
        self.inflight = False
        self.pending = None
        self.seq = 0
        self.job = None
        self._quiet = False
        self._widgets = {}
        self._build(out_dir)
        self.request()

    # -- widgets ---------------------------------------------------------------------------
    def _build(self, out_dir: str) -> None:
        e = self.engine
        self.message = Div(name="message", text="", width=360, styles={"color": "#b00"})
        # What changes on every run is drawn as text glyphs in a figure, never as a Div: a
        # Div's new text re-lays the whole page out (docs/app.md, section 'Latency').
        self.status = ColumnDataSource(name="status", data=dict(text=["starting"], run=[0]))
        self.controller = Select(name="controller", title="controller", width=360,
                                 value=self.state.controller, options=e.controller_names())
        self.controller.on_change("value", self._on_controller)
        self.ref_select = Select(name="reference_choice", title="reference", width=170,
                                 value=self.state.reference, options=e.references())
        self.ref_select.on_change("value", self._on_ref_choice)
        self.ref_text = TextInput(name="reference", title="reference (typed) [m]", width=170,
                                  value=self.state.reference)
        self.ref_text.on_change("value", self._on_ref_text)
        self.period = TextInput(name="sample_period", title="sample period [s] (digital loop)",
                                width=360, value=self._period_text())
        self.period.on_change("value", self._on_period)
        self.gain_box = column(name="gain_box")
        self.plant_box = column(name="plant_box")
        self._make_sliders()
        self.band_toggle = Checkbox(name="band_toggle", label="robustness band", active=False)
        self.band_toggle.on_change("active", self._on_band)
        self.scenarios = TextInput(name="scenarios", title="scenarios", width=120,
                                   value=str(self.state.n_scenarios))
        self.scenarios.on_change("value", self._on_scenarios)
        self.cycles = TextInput(name="cycles", title="optimizer cycles", width=120,
                                value=str(e.problem.optimizer.max_cycles or ""))
        self.tune_button = Button(name="tune", label="tune", button_type="primary", width=110)
        self.tune_button.on_click(self._on_tune)
        self.stop_button = Button(name="stop", label="stop", width=110, disabled=True)
        self.stop_button.on_click(self._on_stop)
        self.progress = ColumnDataSource(name="progress", data=dict(frac=[0.0], text=["idle"]))
        self.f_prog = figure(width=360, height=34, x_range=(0, 1), y_range=(0, 1),
                             toolbar_location=None, min_border=0)  # fmt: skip
        self.f_prog.hbar(y=0.5, height=1, left=0, right="frac", source=self.progress,
                         color="#6baed6")  # fmt: skip
        self.f_prog.text(x=0.02, y=0.5, text="text", source=self.progress,
                         text_baseline="middle", text_font_size="12px")  # fmt: skip
        _bare(self.f_prog)
        self.save_dir = TextInput(name="save_dir", title="save into folder", width=240,
                                  value=out_dir)
        self.save_button = Button(name="save", label="save", width=110)
        self.save_button.on_click(self._on_save)
        self._make_plots()
        controls = column(
            Div(text=f"<b>ehss app</b>: {e.problem.source}", width=360),
            self.controller, row(self.ref_select, self.ref_text), self.period,
            Div(text="<b>gains and settings</b>"), self.gain_box,
            Div(text="<b>plant</b>"), self.plant_box,
            row(self.band_toggle, self.scenarios),
            row(self.cycles, self.tune_button, self.stop_button), self.f_prog,
            row(self.save_dir, self.save_button), self.message, width=380,
        )  # fmt: skip
        plots = column(
            self.f_info,
            row(self.f_x, self.f_e), row(self.f_u, self.f_p),
            row(self.f_mag, self.f_phase), row(self.f_conv, self.bode_note),
        )  # fmt: skip
        self.doc.add_root(row(controls, plots, name="app"))
        # the tables' data, full precision, for scripts and tests (not drawn)
        self.doc.add_root(self.metrics_src)
        self.doc.add_root(self.cons_src)
        self.doc.add_root(self.status)
        self.doc.title = "ehss app"

    def _slider(self, spec):
        """The slider and field of ``spec``: one pair of models per name for the whole
        session (a controller switch reconfigures them), so a name stays unique."""
        log = spec.scale == "log"
        lo, hi = (math.log10(spec.low), math.log10(spec.high)) if log else (spec.low, spec.high)
        val = math.log10(spec.value) if log else spec.value
        if log and spec.value <= 0:
            val = lo
        title = f"{spec.name} [{spec.unit}]" if len(spec.unit) <= 12 else spec.name
        title += " (log)" if log else ""
        fmt = CustomJSTickFormatter(code=_LOG_FORMAT) if log else "0[.]0000"
        conf = dict(title=title, start=lo, end=hi, value=val, step=(hi - lo) / 500,
                    format=fmt, tags=[spec.scale, spec.low, spec.high])  # fmt: skip
        if spec.name in self._widgets:
            s, f = self._widgets[spec.name]
            self._quiet = True
            s.update(**conf)
            f.value = repr(float(spec.value))
            self._quiet = False
            return s, f
        s = Slider(name=f"slider_{spec.name}", width=230, **conf)
        f = TextInput(name=f"field_{spec.name}", value=repr(float(spec.value)), width=110)
        s.on_change("value", partial(self._on_slider, spec.name))
        f.on_change("value", partial(self._on_field, spec.name))
        self._widgets[spec.name] = (s, f)
        return s, f

    def _make_sliders(self) -> None:
        self.sliders, self.fields = {}, {}
        gains, plant = [], []
        for spec in self.engine.sliders(self.state):
            s, f = self._slider(spec)
            self.sliders[spec.name], self.fields[spec.name] = s, f
            if spec.group == "gain":
                gains.append(row(s, f))
            elif not self.plant_box.children:
                plant.append(row(s, f))
        self.gain_box.children = gains
        if plant:
            self.plant_box.children = plant

    def _make_plots(self) -> None:
        self.ts = ColumnDataSource(name="ts", data=dict(t=[], x1=[], r=[], e1=[], u=[], p=[]))
        self.band = ColumnDataSource(name="band", data=dict(t=[], x_lo=[], x_hi=[], e_lo=[],
                                                             e_hi=[], u_lo=[], u_hi=[]))
        # The time plots' ranges are set here from the data, not autoscaled in the browser:
        # an autoscaled range draws each plot twice per run (docs/app.md, section 'Latency').
        t_final = self.engine.problem.objective.t_final
        # no legend (it is measured on every redraw): the title says which line is which
        self.f_x = _fig("position xi1, reference r (dashed), band (shaded)", "xi1, r [m]",
                        Range1d(0, t_final),
                        y_range=Range1d(-1, 1))  # fmt: skip
        xr = self.f_x.x_range
        self.f_x.varea("t", "x_lo", "x_hi", source=self.band, color=_BAND_COLOR, alpha=0.6)
        self.f_x.line("t", "r", source=self.ts, color="#777", line_dash="dashed")
        self.f_x.line("t", "x1", source=self.ts, color="#08519c")
        self.f_e = _fig("tracking error", "e1 [m]", xr, y_range=Range1d(-1, 1))
        self.f_e.varea("t", "e_lo", "e_hi", source=self.band, color=_BAND_COLOR, alpha=0.6)
        self.f_e.line("t", "e1", source=self.ts, color="#a50f15")
        self.f_u = _fig("valve current", "u [A]", xr, y_range=Range1d(-1, 1))
        self.f_u.varea("t", "u_lo", "u_hi", source=self.band, color=_BAND_COLOR, alpha=0.6)
        self.f_u.line("t", "u", source=self.ts, color="#006d2c")
        self.f_p = _fig("load pressure", "xi3 [bar]", xr, y_range=Range1d(-1, 1))
        self.f_p.line("t", "p", source=self.ts, color="#54278f")
        for f in (self.f_x, self.f_e, self.f_u, self.f_p):
            # few labels and no minor ticks: every label is measured on every redraw
            f.yaxis.ticker.desired_num_ticks = 4
            f.axis.minor_tick_line_color = None
            f.min_border_left = 60
        for f in (self.f_u, self.f_p):
            f.xaxis.axis_label = "t [s]"
        for f in (self.f_x, self.f_e):  # the plots below show the shared time axis
            f.xaxis.visible = False
        self.metrics_src = ColumnDataSource(name="metrics", data=dict(metric=[], value=[],
                                                                       text=[], unit=[]))
        self.cons_src = ColumnDataSource(name="constraints", data=dict(metric=[], value=[],
                                                                        bound=[], status=[]))
        self.info = ColumnDataSource(name="info", data=dict(x=[], y=[], text=[], color=[]))
        self.f_info = figure(width=1040, height=190, x_range=(0, 1), y_range=(0, 1),
                             toolbar_location=None, min_border=0)  # fmt: skip
        heads = ColumnDataSource(data=dict(
            x=[0.0, 0.16, 0.27, 0.5, 0.74, 0.85], y=[_HEAD] * 6,
            text=["metric", "value", "unit", "constraint", "value", "met / violated"]))
        self.f_info.text(x="x", y="y", text="text", source=heads, color="#555",
                         text_font_style="bold", text_baseline="top", text_font_size="13px")
        self.f_info.text(x="x", y="y", text="text", color="color", source=self.info,
                         text_baseline="top", text_font_size="13px", text_line_height=1.45)
        _bare(self.f_info)
        self.bode = ColumnDataSource(name="bode", data=dict(w=[], db=[], ph=[]))
        self.bode_cl = ColumnDataSource(name="bode_cl", data=dict(w=[], db=[], ph=[]))
        self.f_mag = _fig("Bode (linearised at rest): magnitude", "|G| [dB]", x_axis_type="log")
        self.f_mag.line("w", "db", source=self.bode, legend_label="plant u -> xi1 [m/A]")
        self.f_mag.line("w", "db", source=self.bode_cl, color="#e6550d",
                        legend_label="closed loop r -> xi1")  # fmt: skip
        self.f_mag.legend.location = "bottom_left"
        self.f_phase = _fig("Bode: phase", "phase [deg]", self.f_mag.x_range, x_axis_type="log")
        self.f_phase.line("w", "ph", source=self.bode)
        self.f_phase.line("w", "ph", source=self.bode_cl, color="#e6550d")
        for f in (self.f_mag, self.f_phase):
            f.xaxis.axis_label = "omega [rad/s]"
        self.bode_note = Div(name="bode_note", text="", width=500, height=60)
        self._bode_key = None
        self.conv = ColumnDataSource(name="convergence", data=dict(cycle=[], best=[]))
        self.f_conv = _fig("tuning: best-so-far cost", "cost", y_axis_type="log")
        self.f_conv.line("cycle", "best", source=self.conv)
        self.f_conv.scatter("cycle", "best", source=self.conv, size=4)
        self.f_conv.xaxis.axis_label = "cycle"

    # -- state changes ---------------------------------------------------------------------
    def _say(self, text: str, error: bool = True) -> None:
        self.message.styles = {"color": "#b00" if error else "#060"}
        self.message.text = text

    def _set_state(self, state) -> None:
        self.state = state
        self.request()

    def _on_slider(self, name, attr, old, new) -> None:
        if self._quiet:
            return
        s = self.sliders[name]
        log, low, high = s.tags[0] == "log", s.tags[1], s.tags[2]
        # 10**log10(high) may round past high: the slider's ends are the box's ends
        value = min(max(10.0**new if log else float(new), low), high)
        try:
            value = self.engine.check_value(self.state, name, value)
        except ValueError as exc:
            self._say(f"{name}: refused: {exc}")
            return
        self._quiet = True
        self.fields[name].value = repr(value)
        self._quiet = False
        self._set_state(self.state.with_value(name, value))

    def _on_field(self, name, attr, old, new) -> None:
        if self._quiet:
            return
        try:
            value = self.engine.check_value(self.state, name, new)
        except ValueError as exc:
            self._say(f"{name}: {new!r} refused: {exc}")
            return
        self._say("")
        self._quiet = True
        s = self.sliders[name]
        s.value = math.log10(value) if s.tags[0] == "log" else value
        self._quiet = False
        self._set_state(self.state.with_value(name, value))

    def set_values(self, values: dict) -> None:
        """Move sliders and fields to ``values`` (name -> value) and run once."""
        state = self.state
        self._quiet = True
        for name, v in values.items():
            if name in self.sliders:
                s = self.sliders[name]
                s.value = min(max(math.log10(v) if s.tags[0] == "log" and v > 0 else v,
                                  s.start), s.end)  # fmt: skip
                self.fields[name].value = repr(float(v))
                state = state.with_value(name, v)
        self._quiet = False
        self._set_state(state)

    def _on_controller(self, attr, old, new) -> None:
        self.state = self.engine.initial_state(new, base=self.state)
        self._make_sliders()
        self._quiet = True
        self.period.value = self._period_text()
        self._quiet = False
        self._say("")
        self.request()

    def _period_text(self) -> str:
        p = self.state.sample_period
        return "continuous" if p is None else repr(float(p))

    def _on_ref_choice(self, attr, old, new) -> None:
        self.ref_text.value = new  # runs _on_ref_text

    def _on_ref_text(self, attr, old, new) -> None:
        try:
            ref = self.engine.check_reference(new)
        except ValueError as exc:
            self._say(f"reference {new!r} refused: {exc}")
            return
        self._say("")
        self._set_state(dataclasses.replace(self.state, reference=ref))

    def _on_period(self, attr, old, new) -> None:
        if self._quiet:
            return
        try:
            p = self.engine.check_sample_period(self.state, new)
        except ValueError as exc:
            self._say(f"sample period {new!r} refused: {exc}")
            return
        self._say("")
        self._set_state(dataclasses.replace(self.state, sample_period=p))

    def _on_band(self, attr, old, new) -> None:
        self._set_state(dataclasses.replace(self.state, band=bool(new)))

    def _on_scenarios(self, attr, old, new) -> None:
        try:
            n = self.engine.check_scenarios(new)
        except ValueError as exc:
            self._say(f"scenarios {new!r} refused: {exc}")
            return
        self._say("")
        self._set_state(dataclasses.replace(self.state, n_scenarios=n))

    # -- evaluation ------------------------------------------------------------------------
    def request(self) -> None:
        """Evaluate the current state now, or once the run in flight is back."""
        if self.inflight:
            self.pending = self.state
            return
        self._submit(self.state)

    def _submit(self, state) -> None:
        self.inflight = True
        fut = self.evaluator.submit(state)
        fut.add_done_callback(lambda f: self.doc.add_next_tick_callback(partial(self._done, f)))

    def _done(self, fut) -> None:
        self.inflight = False
        pending, self.pending = self.pending, None
        try:
            out = fut.result()
        except Exception as exc:  # a worker that died: say so, keep the page
            out = {"error": f"the evaluation failed: {type(exc).__name__}: {exc}"}
        if pending is not None and pending != out.get("state"):
            self._submit(pending)
        self._show(out)

    def _show(self, out: dict) -> None:
        self.seq += 1
        if out.get("error"):
            self._say(out["error"])
            text = f"run {self.seq}: refused, the plots show the last valid state"
            d = {k: list(v) for k, v in self.info.data.items()}
            if d["text"]:
                d["text"][0], d["color"][0] = text, "#b00"
                self.info.data = d
            self.status.data = dict(text=[text], run=[self.seq])
            return
        self.ts.data = dict(t=out["t"], x1=out["x1"], r=out["r"], e1=out["e1"], u=out["u"],
                            p=out["p"] / 1e5)  # fmt: skip
        m = out["metrics"]
        names = list(m)
        self.metrics_src.data = dict(
            metric=names, value=np.array([m[k] for k in names], dtype=float),
            text=[_fmt(m[k]) for k in names], unit=[METRIC_UNITS[k] for k in names],
        )  # fmt: skip
        cons = out["constraints"]
        self.cons_src.data = dict(
            metric=[f"{c['metric']} ({c['mode']})" for c in cons],
            value=[_fmt(c["value"]) for c in cons],
            bound=[f"<= {c['max']:g} {c['unit']}" for c in cons],
            status=["met" if c["met"] else "VIOLATED" for c in cons],
        )  # fmt: skip
        band = out.get("band")
        self._show_band(band)
        b = band or {}
        for f, series in ((self.f_x, (out["x1"], out["r"], b.get("x_lo"), b.get("x_hi"))),
                          (self.f_e, (out["e1"], b.get("e_lo"), b.get("e_hi"))),
                          (self.f_u, (out["u"], b.get("u_lo"), b.get("u_hi"))),
                          (self.f_p, (out["p"] / 1e5,))):
            f.y_range.update(**_span(series))
        self._show_bode(out.get("bode"))
        if out["success"]:
            head = f"run {self.seq}: ok, Obj = {_fmt(m['Obj'])}"
        else:
            head = (f"run {self.seq}: FAILED at t = {_fmt(out['failure_time'])} s: "
                    f"{out['message']}")  # fmt: skip
        tail = ""
        if band is not None:
            first = ""
            if band["failures"]:
                first = f", first at t = {_fmt(min(f['time'] for f in band['failures']))} s"
            tail = (f"; band: {band['n_failed']} of {band['n']} scenarios failed{first}, "
                    f"Obj median {_fmt(band['obj_median'])}, worst {_fmt(band['obj_worst'])}")
        self._status(f"{head}{tail} (computed in {1e3 * out['wall_s']:.1f} ms)",
                     not out["success"], names, m, cons)  # fmt: skip

    def _status(self, text, bad, names=(), m=None, cons=()) -> None:
        """The status line, the metrics and the constraints as text in ``f_info``: one
        multi-line text per column (few items: each one is measured on every redraw)."""
        rows = [(0.0, 0.97, text, "#b00" if bad else "#111")]
        if names:
            rows += [(0.0, _BODY, "\n".join(names), "#111"),
                     (0.16, _BODY, "\n".join(_fmt(m[k]) for k in names), "#111"),
                     (0.27, _BODY, "\n".join(METRIC_UNITS[k] for k in names), "#555")]
        if names and not cons:
            rows.append((0.5, _BODY, "the problem has no constraints", "#555"))
        if cons:
            rows += [(0.5, _BODY, "\n".join(f"{c['metric']} <= {c['max']:g} {c['unit']} "
                                             f"({c['mode']})" for c in cons), "#111"),
                     (0.74, _BODY, "\n".join(_fmt(c["value"]) for c in cons), "#111")]
            for i, c in enumerate(cons):  # one item each: its own colour
                rows.append((0.85, _BODY, "\n" * i + ("met" if c["met"] else "VIOLATED"),
                             "#060" if c["met"] else "#b00"))  # fmt: skip
        x, y, t, col = zip(*rows, strict=True)
        self.info.data = dict(x=list(x), y=list(y), text=list(t), color=list(col))
        self.status.data = dict(text=[text], run=[self.seq])

    def _show_band(self, band) -> None:
        if band is None:
            if len(self.band.data["t"]):  # already empty: no redraw
                self.band.data = dict(t=[], x_lo=[], x_hi=[], e_lo=[], e_hi=[], u_lo=[], u_hi=[])
            return
        self.band.data = {k: band[k] for k in ("t", "x_lo", "x_hi", "e_lo", "e_hi", "u_lo",
                                                "u_hi")}  # fmt: skip

    def _show_bode(self, bode) -> None:
        key = None if bode is None else (tuple(bode.get("plant_db", ())),
                                         bode.get("closed_loop") is not None and
                                         tuple(bode["closed_loop"]["db"]))  # fmt: skip
        if key is not None and key == self._bode_key:
            return  # unchanged: sending it again would only redraw it
        self._bode_key = key
        if bode is None or "error" in bode:
            self.bode.data = dict(w=[], db=[], ph=[])
            self.bode_cl.data = dict(w=[], db=[], ph=[])
            self.bode_note.text = f"no linearisation: {bode.get('error') if bode else ''}"
            return
        w = bode["omega"]
        self.bode.data = dict(w=w, db=bode["plant_db"], ph=bode["plant_phase"])
        cl = bode["closed_loop"]
        if cl is None:
            self.bode_cl.data = dict(w=[], db=[], ph=[])
            note = ("Closed-loop Bode: only for a continuous linear law (pid); this law is "
                    "nonlinear, the plot shows the plant's linearisation.")  # fmt: skip
        else:
            self.bode_cl.data = dict(w=w, db=cl["db"], ph=cl["phase"])
            note = "Closed loop r -> xi1 of the PID on the plant linearised at rest."
        self.bode_note.text = note

    # -- tuning and saving -----------------------------------------------------------------
    def _progress(self, fraction: float, text: str) -> None:
        frac = 0.0 if math.isnan(fraction) else float(fraction)
        self.progress.data = dict(frac=[frac], text=[text])

    def _on_tune(self) -> None:
        from .worker import TuningJob

        if self.job is not None:
            return
        try:
            problem = self.engine.problem_for(self.state)
            n = self.engine.check_cycles(self.cycles.value)
            problem = problem.with_optimizer(max_cycles=n, max_evals=None, max_time=None)
        except ValueError as exc:
            self._say(f"tune refused: {exc}")
            return
        self.conv.data = dict(cycle=[], best=[])
        self.job = TuningJob(problem)
        self.tune_button.disabled, self.stop_button.disabled = True, False
        self._progress(0.0, "tuning: starting")
        self._poller = self.doc.add_periodic_callback(self._poll, 250)

    def _poll(self) -> None:
        job = self.job
        if job is None:
            return
        st = job.poll()
        prog = st["progress"]
        if prog is not None and prog["history"]:
            h = np.asarray(prog["history"], dtype=float)
            self.conv.data = dict(cycle=np.arange(h.size), best=np.where(np.isfinite(h), h,
                                                                         np.nan))  # fmt: skip
        frac = st["fraction"]
        if not st["done"]:
            best = _fmt(prog["history"][-1]) if prog and prog["history"] else "-"
            self._progress(
                frac, f"cycle {prog['nit'] if prog else 0}, best {best}")
            return
        self._end_job()
        res = st["result"]
        if not res.get("ok"):
            self._progress(frac, "tuning failed")
            self._say(f"tuning failed: {res.get('error')}")
            return
        h = np.asarray(res["history"], dtype=float)
        self.conv.data = dict(cycle=np.arange(h.size), best=np.where(np.isfinite(h), h, np.nan))
        self._progress(
            1.0, f"done: best {_fmt(res['fun'])} after {res['nfev']} evaluations "
            f"({res['wall_s']:.1f} s)")  # fmt: skip
        self._say("sliders moved to the tuned gains", error=False)
        self.last_tuning = res
        self.set_values({k: v for k, v in res["tunables"].items() if k in res["names"]})

    def _end_job(self) -> None:
        self.doc.remove_periodic_callback(self._poller)
        self.job = None
        self.tune_button.disabled, self.stop_button.disabled = False, True

    def _on_stop(self) -> None:
        if self.job is not None:
            self.job.stop()
            self._end_job()
            self._progress(0.0, "stopped")

    def _on_save(self) -> None:
        folder = self.save_dir.value.strip()
        if not folder:
            self._say("save refused: give a folder")
            return
        fut = self.evaluator.submit_save(self.state, folder)
        fut.add_done_callback(lambda f: self.doc.add_next_tick_callback(
            partial(self._saved, f, folder)))  # fmt: skip

    def _saved(self, fut, folder) -> None:
        try:
            fut.result()
        except Exception as exc:
            self._say(f"save failed: {type(exc).__name__}: {exc}")
            return
        self._say(f"saved {folder}/best.json and {folder}/problem.toml", error=False)

    def close(self) -> None:
        if self.job is not None:
            self.job.stop()
            self.job = None
