"""The validation report: ``report.json`` (every run, mean ± std, pass/fail) and a figure.

The figure (``figure.png``, 8-bit grayscale, written with :mod:`angvel.instrument.optics.hologram_png`; matplotlib is
not a dependency) is drawn with numpy. Like paper Fig. 3b–d, each of its first three panels
shows one run's measured burst (solid, dark) over its simulated burst (dashed, grey), both
normalised to their maximum, against frame number; the runs are those of the grid nearest to
the paper's examples (D, Ω) = (1250, 654), (1265, 548), (1250, 223). The fourth panel is the
map of correlations over the grid (D down, Ω across; black = 0.80 or less, white = 1.00) with
runs below the threshold crossed out. ``report.json`` says which runs the panels show.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

from angvel.instrument import __version__
from angvel.instrument.validate.run import ValidationResult

from angvel.instrument.optics.hologram_png import encode_png_gray8

#: The runs of paper Fig. 3b–d, (D px, Ω rad/s).
PAPER_EXAMPLES = ((1250.0, 654.0), (1265.0, 548.0), (1250.0, 223.0))
PANEL_W, PANEL_H, MARGIN = 420, 260, 16
INK, GREY, PAPER, FRAME = 0, 140, 255, 90


def _line(img: np.ndarray, x: np.ndarray, y: np.ndarray, value: int, dash: int = 0, width: int = 2) -> None:
    """Draw a polyline through pixel coordinates (x right, y down) by dense sampling; dashed
    with ``dash``-pixel strokes and gaps if dash > 0."""
    pts_x, pts_y = [], []
    for x0, y0, x1, y1 in zip(x[:-1], y[:-1], x[1:], y[1:], strict=True):
        n = int(max(abs(x1 - x0), abs(y1 - y0))) + 2
        s = np.linspace(0.0, 1.0, n)
        pts_x.append(x0 + s * (x1 - x0))
        pts_y.append(y0 + s * (y1 - y0))
    if not pts_x:
        return
    px, py = np.concatenate(pts_x), np.concatenate(pts_y)
    if dash > 0:
        arc = np.concatenate([[0.0], np.cumsum(np.hypot(np.diff(px), np.diff(py)))])
        keep = (arc // dash) % 2 == 0
        px, py = px[keep], py[keep]
    h, w = img.shape
    for dx in range(width):
        for dy in range(width):
            c = np.clip(np.rint(px).astype(int) + dx, 0, w - 1)
            r = np.clip(np.rint(py).astype(int) + dy, 0, h - 1)
            img[r, c] = value


def _box(img: np.ndarray, r0: int, c0: int, h: int, w: int) -> None:
    img[r0, c0 : c0 + w] = FRAME
    img[r0 + h - 1, c0 : c0 + w] = FRAME
    img[r0 : r0 + h, c0] = FRAME
    img[r0 : r0 + h, c0 + w - 1] = FRAME


def _burst_panel(img: np.ndarray, r0: int, c0: int, measured: np.ndarray, simulated: np.ndarray) -> None:
    _box(img, r0, c0, PANEL_H, PANEL_W)
    inner_w, inner_h = PANEL_W - 2 * MARGIN, PANEL_H - 2 * MARGIN
    n = max(measured.size, simulated.size)
    for k in range(5):  # ticks at 0, ¼, ½, ¾, 1 of the frames
        c = c0 + MARGIN + round(k * inner_w / 4)
        img[r0 + PANEL_H - MARGIN : r0 + PANEL_H - MARGIN + 5, c] = FRAME
    for values, shade, dash in ((simulated, GREY, 6), (measured, INK, 0)):
        v = np.asarray(values, dtype=np.float64)
        peak = float(np.max(np.abs(v))) or 1.0
        x = c0 + MARGIN + np.arange(v.size) * inner_w / max(n - 1, 1)
        y = r0 + MARGIN + (1.0 - np.clip(v / peak, -0.05, 1.0)) * inner_h
        _line(img, x, y, shade, dash)


def _map_panel(img: np.ndarray, r0: int, c0: int, result: ValidationResult) -> None:
    _box(img, r0, c0, PANEL_H, PANEL_W)
    nd, no = len(result.grid.D), len(result.grid.omega)
    cw, ch = (PANEL_W - 2 * MARGIN) // no, (PANEL_H - 2 * MARGIN) // nd
    corr = result.correlations.reshape(nd, no)
    for i in range(nd):
        for j in range(no):
            shade = int(np.clip((corr[i, j] - 0.8) / 0.2, 0.0, 1.0) * 255)
            rr, cc = r0 + MARGIN + i * ch, c0 + MARGIN + j * cw
            img[rr : rr + ch - 2, cc : cc + cw - 2] = shade
            _box(img, rr, cc, ch - 2, cw - 2)
            if corr[i, j] < result.threshold:
                xs = np.array([cc, cc + cw - 3.0])
                _line(img, xs, np.array([rr, rr + ch - 3.0]), GREY, width=1)
                _line(img, xs, np.array([rr + ch - 3.0, rr]), GREY, width=1)


def example_runs(result: ValidationResult) -> list[int]:
    """Indices of the runs nearest (in D/100 px and Ω/100 rad/s) to the paper's examples."""
    out = []
    for d, o in PAPER_EXAMPLES:
        dist = [math.hypot((r.point.D - d) / 100.0, (r.point.omega - o) / 100.0) for r in result.runs]
        out.append(int(np.argmin(dist)))
    return out


def render_figure(result: ValidationResult) -> np.ndarray:
    """The figure as a 2-D uint8 image (see the module docstring)."""
    img = np.full((2 * PANEL_H + 3 * 10, 2 * PANEL_W + 3 * 10), PAPER, dtype=np.uint8)
    cells = [(10, 10), (10, 20 + PANEL_W), (20 + PANEL_H, 10)]
    for (r0, c0), k in zip(cells, example_runs(result), strict=True):
        run = result.runs[k]
        _burst_panel(img, r0, c0, run.measured, run.simulated)
    _map_panel(img, 20 + PANEL_H, 20 + PANEL_W, result)
    return img


def report_dict(result: ValidationResult) -> dict:
    """Everything report.json holds."""
    t = result.threshold
    s = result.settings
    examples = example_runs(result)
    return {
        "angvel_version": __version__,
        "experiment": "DMD validation of the simulated bursts (paper Sec. 3), Eq. 2",
        "rig": result.rig,
        "grid": result.grid.describe(),
        "hologram": result.hologram,
        "settings": {
            "frame_rate_hz": s.frame_rate_hz,
            "daq_rate_hz": s.acquisition.rate_hz,
            "daq_range_v": s.acquisition.range_v,
            "dark_s": s.acquisition.dark_s,
            "lowpass": {"kind": "butterworth", "order": s.frame_averaging.order, "cutoff_hz": s.frame_averaging.cutoff_hz},
            "middle_fraction": s.frame_averaging.middle_fraction,
        },
        "threshold": t,
        "n_runs": len(result.runs),
        "mean": result.mean,
        "std": result.std,
        "min": float(result.correlations.min()),
        "max": float(result.correlations.max()),
        "runs_below_threshold": int(np.count_nonzero(result.correlations < t)),
        "passed": result.passed,
        "verdict": f"{'PASS' if result.passed else 'FAIL'}: mean {result.mean:.4f} ± {result.std:.4f} "
        f"{'>=' if result.passed else '<'} {t:g}",
        "elapsed_s": result.elapsed_s,
        "runs": [r.describe(t) for r in result.runs],
        "figure": {
            "file": "figure.png",
            "panels": [
                {"panel": name, **result.runs[k].point.describe(), "correlation": result.runs[k].correlation}
                for name, k in zip(("top left", "top right", "bottom left"), examples, strict=True)
            ]
            + [{"panel": "bottom right", "content": "correlation map, D down, omega across, 0.80 black .. 1.00 white"}],
            "lines": "measured solid dark, simulated dashed grey, each normalised to its maximum, x = frame",
        },
    }


def write_report(result: ValidationResult, out_dir: str | Path) -> tuple[Path, Path]:
    """Write ``report.json`` and ``figure.png`` into ``out_dir`` (created); return both paths."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    report = out / "report.json"
    report.write_text(json.dumps(report_dict(result), indent=2) + "\n")
    figure = out / "figure.png"
    figure.write_bytes(encode_png_gray8(render_figure(result), {"Title": "angvel validation, measured vs simulated"}))
    return report, figure
