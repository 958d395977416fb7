"""Figures and the self-contained report (ehss.report, scripts/check_report.py)."""

from __future__ import annotations

import base64
import csv
import importlib.util
import math
import re
from pathlib import Path

import numpy as np
import pytest

from ehss import report
from ehss.simulate import SimulationResult

ROOT = Path(__file__).resolve().parents[1]
PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


def _fake(gain: float, spike: float, t=None) -> SimulationResult:
    t = np.linspace(0.0, 2.0, 2001) if t is None else t
    r = 0.05 * np.sin(np.pi * t)
    xi1 = r + 0.01 * np.exp(-gain * t)
    x = np.column_stack([xi1, np.gradient(xi1, t), np.zeros_like(t)])
    u = spike * np.exp(-t / 0.002) + 0.1 * np.cos(np.pi * t)
    return SimulationResult(
        t=t, x=x, u=u, r=r, state_labels=("xi1", "xi2", "xi3"), metrics={}, success=True,
        status=0, message="ok", stats={}, settings={},
    )  # fmt: skip


@pytest.fixture(scope="module")
def runs():
    return [_fake(5.0, 8.0), _fake(2.0, 1.0)], ["paper", "tuned"]


def _assert_png(path: Path, min_bytes: int = 5000):
    import matplotlib.image as mpimg

    assert path.is_file()
    data = path.read_bytes()
    assert data[:8] == PNG_MAGIC
    assert len(data) > min_bytes
    img = mpimg.imread(path)
    assert img.ndim == 3 and img.shape[0] > 200 and img.shape[1] > 300
    assert img[..., :3].std() > 0.01  # not a blank canvas


@pytest.fixture(scope="module")
def figures(runs, tmp_path_factory):
    results, labels = runs
    d = tmp_path_factory.mktemp("figs")
    rng = np.random.default_rng(0)
    lam = np.linspace(1.0, 20.0, 12)
    gamma = np.logspace(-12, -8, 9)
    obj = (lam[None, :] - 13.0) ** 2 + 10.0 * (np.log10(gamma[:, None]) + 10.0) ** 2 + 1.0
    obj[-2:, -3:] = np.inf  # a failed corner
    hist = [np.sort(rng.uniform(1, 500, 40))[::-1] for _ in range(3)]
    t = results[0].t
    out = {
        "response": report.plot_response(results, labels, d / "response.png", title="Fig. 6"),
        "response_crop": report.plot_response(
            results, labels, d / "crop.png", panels=("output", "control"), t_max=0.5
        ),
        "zoom": report.plot_control_zoom(results, labels, d / "zoom.png"),
        "convergence": report.plot_convergence(hist, d / "conv.png", paper_value=2.0),
        "crowd": report.plot_convergence([h * (1 + k) for k, h in enumerate(hist * 4)],
                                         d / "crowd.png"),
        "landscape": report.plot_landscape(
            lam, gamma, obj, d / "land.png", abc_points=[(12.0, 3e-11), (14.0, 2e-10)],
            paper_point=report.PAPER_OPTIMUM, title="Obj landscape",
        ),
        "bound": report.plot_bound(t, 1e-2 * np.exp(-3 * t) + 1e-9, 2e-2, d / "bound.png"),
    }  # fmt: skip
    return out


def test_every_plot_writes_a_png(figures):
    assert len(figures) == 7
    for name, path in figures.items():
        assert isinstance(path, Path), name
        _assert_png(path)


@pytest.fixture
def saved(monkeypatch):
    """The matplotlib Figures the plot functions save, in order (their data is checked)."""
    from ehss.report import figures as fig_module

    figs = []
    save = fig_module._save

    def keep(fig, path):
        figs.append(fig)
        return save(fig, path)

    monkeypatch.setattr(fig_module, "_save", keep)
    return figs


def _ydata(ax):
    return [np.asarray(line.get_ydata(), dtype=float) for line in ax.get_lines()]


def test_response_figure_holds_the_runs_and_the_reference(runs, saved, tmp_path):
    results, labels = runs
    report.plot_response(results, labels, tmp_path / "r.png")
    (fig,) = saved
    out, err, ctl = fig.axes
    y = _ydata(out)
    np.testing.assert_array_equal(y[0], results[0].x[:, 0])
    np.testing.assert_array_equal(y[1], results[1].x[:, 0])
    np.testing.assert_array_equal(y[2], results[0].r)
    assert out.get_lines()[2].get_linestyle() == "--"
    np.testing.assert_array_equal(_ydata(err)[1], results[1].e1)
    np.testing.assert_array_equal(_ydata(ctl)[0], results[0].u)
    assert "[m]" in out.get_ylabel() and "[A]" in ctl.get_ylabel() and "[s]" in ctl.get_xlabel()
    legend = [t.get_text() for t in out.get_legend().get_texts()]
    assert legend == ["paper", "tuned", "reference $r$"]


def test_cropped_response_and_zoom_windows(runs, saved, tmp_path):
    results, labels = runs
    report.plot_response(results, labels, tmp_path / "c.png", panels=("control",), t_max=0.5)
    report.plot_control_zoom(results, labels, tmp_path / "z.png")
    crop, zoom = saved
    (ax,) = crop.axes
    t = np.asarray(ax.get_lines()[0].get_xdata())
    assert t.max() <= 0.5 and t.size == int((results[0].t <= 0.5).sum())
    first, whole = zoom.axes
    assert first.get_xlim() == pytest.approx((0.0, 20.0))  # the first 20 ms, in ms
    keep = results[0].t <= 0.02
    np.testing.assert_allclose(first.get_lines()[0].get_xdata(), results[0].t[keep] * 1e3)
    np.testing.assert_array_equal(first.get_lines()[0].get_ydata(), results[0].u[keep])
    np.testing.assert_array_equal(whole.get_lines()[1].get_ydata(), results[1].u)


def test_convergence_figure_draws_running_minima(saved, tmp_path):
    hist = [np.array([5.0, 7.0, 3.0, np.nan, 2.5]), np.array([400.0, 90.0, 95.0])]
    report.plot_convergence(hist, tmp_path / "c.png", paper_value=2.0)
    many = [np.array([10.0, 8.0 - k / 10, 4.0]) for k in range(12)]
    report.plot_convergence(many, tmp_path / "m.png")
    few, crowd = saved
    (ax,) = few.axes
    y = _ydata(ax)
    np.testing.assert_array_equal(y[0], [5.0, 5.0, 3.0, 3.0, 2.5])
    np.testing.assert_array_equal(y[1], [400.0, 90.0, 90.0])
    np.testing.assert_array_equal(y[2], [2.0, 2.0])  # the paper's value, dashed
    assert ax.get_yscale() == "log"  # 2 to 400 spans more than a decade
    (ax,) = crowd.axes
    y = _ydata(ax)
    assert len(y) == 13  # 12 runs and their median
    np.testing.assert_allclose(y[-1], np.median(np.array(many), axis=0))
    assert ax.get_yscale() == "linear"
    assert [t.get_text() for t in ax.get_legend().get_texts()] == ["runs (n = 12)", "median"]


def test_landscape_figure_maps_the_grid_and_marks_the_points(saved, tmp_path):
    lam = np.array([1.0, 2.0, 4.0])
    gamma = np.array([1e-12, 1e-10])
    obj = np.array([[3.0, 2.0, np.inf], [5.0, 1.5, 40.0]])
    report.plot_landscape(lam, gamma, obj, tmp_path / "l.png", abc_points=[(2.5, 3e-11)],
                          paper_point=report.PAPER_OPTIMUM)  # fmt: skip
    (fig,) = saved
    ax = fig.axes[0]
    (mesh,) = ax.collections[:1]
    data = mesh.get_array()
    np.testing.assert_array_equal(data.mask.ravel(), ~np.isfinite(obj).ravel())
    np.testing.assert_array_equal(data.compressed(), obj[np.isfinite(obj)])
    assert ax.get_yscale() == "log" and "lambda" in ax.get_xlabel()
    points = [np.asarray(c.get_offsets()) for c in ax.collections[1:]]
    np.testing.assert_array_equal(points[0], [[2.5, 3e-11]])  # ABC result
    np.testing.assert_array_equal(points[1], [[2.0, 1e-10]])  # the grid minimum (1.5)
    np.testing.assert_array_equal(points[2], [report.PAPER_OPTIMUM])


def test_bound_and_estimate_figures(saved, tmp_path):
    t = np.linspace(0.0, 1.0, 11)
    e2 = np.exp(-t)
    e2[3] = 0.0  # not drawable on a log axis: left out
    report.plot_bound(t, e2, 2.0, tmp_path / "b.png")
    report.plot_estimates(t, {"run": 3.0 * t}, 2.0 * t, tmp_path / "e.png")
    bound, est = saved
    (ax,) = bound.axes
    y = _ydata(ax)
    assert np.isnan(y[0][3]) and np.array_equal(np.delete(y[0], 3), np.delete(e2, 3))
    np.testing.assert_array_equal(y[1], [2.0, 2.0])
    assert ax.get_yscale() == "log"
    (ax,) = est.axes
    y = _ydata(ax)
    np.testing.assert_array_equal(y[0], 2.0 * t)
    np.testing.assert_array_equal(y[1], 3.0 * t)


def test_response_csv(runs, tmp_path):
    results, labels = runs
    path = report.write_response_csv(results, labels, tmp_path / "resp.csv")
    with open(path) as fh:
        rows = list(csv.reader(fh))
    assert rows[0] == ["t_s", "r_m", "paper_xi1_m", "paper_e1_m", "paper_u_A",
                       "tuned_xi1_m", "tuned_e1_m", "tuned_u_A"]  # fmt: skip
    data = np.array(rows[1:], dtype=float)
    assert data.shape == (results[0].t.size, 8)
    np.testing.assert_allclose(data[:, 3], results[0].e1, rtol=1e-10, atol=1e-15)
    other = _fake(1.0, 1.0, t=np.linspace(0.0, 2.0, 101))
    with pytest.raises(ValueError, match="share one time grid"):
        report.write_response_csv([results[0], other], ["a", "b"], tmp_path / "bad.csv")


def test_response_csv_is_the_csv_modules_bytes_with_empty_cells_for_missing_numbers(tmp_path):
    """The fast writer gives exactly what ``csv.writer`` over f"{v:.12g}" cells gave,
    including a failed run's empty tail, signed zeros, infinities and extreme magnitudes."""
    t = np.linspace(0.0, 2.0, 2001)
    a, b = _fake(5.0, 8.0, t), _fake(2.0, 1.0, t)
    a.u[:4] = [-0.0, 1e-300, -3.25e12, np.inf]
    a.x[5:9, 0] = [np.nan, 1.0 / 3.0, -2.0 / 3.0, 123456789.123456789]
    failed = SimulationResult(
        t=t[:700], x=b.x[:700], u=b.u[:700], r=b.r[:700], state_labels=b.state_labels,
        metrics={}, success=False, status=1, message="pressure limit",
        stats={"failure_time_s": float(t[699])}, settings={},
    )  # fmt: skip
    path = report.write_response_csv([a, failed], ["x", "y"], tmp_path / "r.csv")
    cols = [t, a.r, a.x[:, 0], a.e1, a.u]
    cols += [np.concatenate([v, np.full(t.size - 700, np.nan)]) for v in
             (failed.x[:, 0], failed.e1, failed.u)]  # fmt: skip
    ref = tmp_path / "ref.csv"
    with open(ref, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["t_s", "r_m", "x_xi1_m", "x_e1_m", "x_u_A", "y_xi1_m", "y_e1_m", "y_u_A"])
        for row in np.column_stack(cols):
            w.writerow(["" if math.isnan(v) else f"{v:.12g}" for v in row])
    assert path.read_bytes() == ref.read_bytes()
    rows = list(csv.reader(path.read_text().splitlines()))
    assert rows[1 + 699][5] != "" and rows[1 + 700][5:] == ["", "", ""]


def test_argument_errors(runs, tmp_path):
    results, labels = runs
    with pytest.raises(ValueError, match="one entry per result"):
        report.plot_response(results, labels[:1], tmp_path / "x.png")
    with pytest.raises(ValueError, match="panels"):
        report.plot_response(results, labels, tmp_path / "x.png", panels=("speed",))
    with pytest.raises(ValueError, match=r"shape \(len\(gamma\), len\(lam\)\)"):
        report.plot_landscape([1, 2], [1e-10, 1e-9, 1e-8], np.ones((2, 3)), tmp_path / "x.png")


def test_markdown_subset():
    text = (
        "Intro with `a<b` and **bold** and *it* and snake_case_name.\n\n"
        "### Sub\n\n- one\n- two `x`\n\n```python\nif a < b:\n    pass\n```\n\n"
        "| k | v |\n|---|--:|\n| a | 1 |\n"
    )
    out = report.markdown_to_html(text)
    assert "<code>a&lt;b</code>" in out and "<strong>bold</strong>" in out
    assert "<em>it</em>" in out and "snake_case_name" in out
    assert "<h3>Sub</h3>" in out and "<ul><li>one</li><li>two <code>x</code></li></ul>" in out
    assert '<pre><code class="language-python">if a &lt; b:\n    pass</code></pre>' in out
    assert '<td style="text-align:right">1</td>' in out
    assert "<script>" not in report.markdown_to_html("<script>alert(1)</script>")


@pytest.fixture(scope="module")
def written(figures, tmp_path_factory):
    out = tmp_path_factory.mktemp("report")
    sections = [
        {
            "title": "Closed-loop response",
            "body": "The **paper** gains track the reference; see `Fig. 6`.\n\n- a bullet",
            "figures": [(figures["response"], "Output, error and control (paper vs tuned)"),
                        (figures["zoom"], "Control input: first 20 ms and whole run")],
            "tables": [{"caption": "Scores", "header": ["run", "Obj", "IAE [m s]"],
                        "rows": [["paper", 2.5, 1.25e-4], ["tuned", 1.75, float("inf")]]}],
        },
        {
            "title": "Tuning",
            "body": "Grid & ABC <runs>.",
            "figures": [(figures["landscape"], "Obj over (lambda, gamma_a)"),
                        (figures["convergence"], "Best-so-far objective")],
        },
    ]  # fmt: skip
    prov = {"package": "ehss 0.1.0", "git": "abc1234", "seed": 7, "spec": {"n": 3}}
    md, html_path = report.write_report(out, "ehss report", sections, prov)
    return md, html_path, 4


def test_report_is_self_contained(written, figures):
    md, html_path, n_fig = written
    page = html_path.read_text()
    assert "http://" not in page and "https://" not in page
    assert 'src="file' not in page and "<link" not in page
    srcs = re.findall(r'<img src="([^"]+)" alt="([^"]+)"', page)
    assert len(srcs) == n_fig
    assert all(s.startswith("data:image/png;base64,") for s, _ in srcs)
    first = base64.b64decode(srcs[0][0].split(",", 1)[1])
    assert first == figures["response"].read_bytes()
    assert srcs[0][1] == "Output, error and control (paper vs tuned)"
    for cell in ("<td>paper</td>", "<td>2.5</td>", "<td>0.000125</td>", "<td>inf</td>",
                 "<td>abc1234</td>", "Grid &amp; ABC &lt;runs&gt;."):  # fmt: skip
        assert cell in page
    assert "imagesOk" in page


def test_markdown_references_figures(written, figures):
    md, _, _ = written
    text = md.read_text()
    for path in figures["response"], figures["landscape"]:
        m = re.search(r"!\[[^\]]*\]\(([^)]+" + re.escape(path.name) + r")\)", text)
        assert m is not None
        assert (md.parent / m.group(1)).resolve() == path.resolve()
    assert "| paper | 2.5 | 0.000125 |" in text and "## Provenance" in text


def _load_checker():
    spec = importlib.util.spec_from_file_location(
        "check_report", ROOT / "scripts" / "check_report.py"
    )
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_chromium_renders_every_figure(written, tmp_path):
    """Needs Debian's chromium (CI installs it; locally: apt-get install -y chromium)."""
    checker = _load_checker()
    assert checker.find_chromium() is not None, (
        "chromium is not installed; install it with: apt-get install -y chromium"
    )
    _, html_path, n_fig = written
    shot = tmp_path / "shot.png"
    n_ok, n_total = checker.check_report(html_path, screenshot=shot)
    assert n_ok == n_total == n_fig
    _assert_png(shot, min_bytes=1000)


def test_checker_exit_codes(written, tmp_path, monkeypatch, capsys):
    checker = _load_checker()
    monkeypatch.setattr(checker, "find_chromium", lambda: None)
    assert checker.main([str(written[1])]) == 2
    assert "chromium not found" in capsys.readouterr().err
