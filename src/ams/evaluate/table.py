"""`ams table`: the paper's Table I layout from saved evaluations (Markdown, CSV, LaTeX)."""

from __future__ import annotations

import json
from pathlib import Path

from ams.errors import AmsError
from ams.learn.config import TRAIN_PRESETS

# (group, metric, header, lower is better)
COLUMNS = (
    ("mocap", "g_mpjpe_mm", "MoCap g-MPJPE", True),
    ("mocap", "mpjpe_mm", "MoCap MPJPE", True),
    ("mocap", "success_pct", "MoCap Succ. %", False),
    ("synthetic", "contact_mismatch_pct", "Syn. Cont. %", True),
    ("synthetic", "slippage_m_s", "Syn. Slip. m/s", True),
    ("synthetic", "g_mpjpe_mm", "Syn. g-MPJPE", True),
    ("synthetic", "mpjpe_mm", "Syn. MPJPE", True),
    ("synthetic", "success_pct", "Syn. Succ. %", False),
    ("all", "g_mpjpe_mm", "All g-MPJPE", True),
    ("all", "mpjpe_mm", "All MPJPE", True),
    ("all", "success_pct", "All Succ. %", False),
)
ROW_NAMES = {name: row.label for name, row in TRAIN_PRESETS.items()}


def load_metrics(path: Path) -> dict:
    """metrics.json of an evaluation folder (or of a run's eval/ folder)."""
    for candidate in (path / "metrics.json", path / "eval" / "metrics.json", path):
        if candidate.is_file():
            try:
                data = json.loads(candidate.read_text())
            except (json.JSONDecodeError, UnicodeDecodeError) as exc:
                raise AmsError(f"{candidate}: unreadable metrics ({exc})") from None
            groups = data.get("groups") if isinstance(data, dict) else None
            if not (isinstance(groups, dict)
                    and all(isinstance(v, dict) for v in groups.values())):
                raise AmsError(f"{candidate}: not the metrics.json of `ams eval` (no groups "
                               "of metrics)")
            return data
    raise AmsError(f"{path}: no metrics.json (run `ams eval` first)")


def table_rows(paths: list[Path]) -> list[tuple[str, list[float | None]]]:
    rows = []
    for path in paths:
        data = load_metrics(path)
        groups = data["groups"]
        values = [groups.get(g, {}).get(m) for g, m, _, _ in COLUMNS]
        rows.append((ROW_NAMES.get(data.get("preset", ""), data.get("preset", str(path))),
                     values))
    return rows


def _best(rows, column: int) -> float | None:
    values = [r[1][column] for r in rows if r[1][column] is not None]
    if not values:
        return None
    return min(values) if COLUMNS[column][3] else max(values)


def _fmt(value: float | None, metric: str) -> str:
    if value is None:
        return "–"
    return f"{value:.3f}" if metric == "slippage_m_s" else f"{value:.2f}"


def render(rows) -> dict[str, str]:
    """Markdown (best bold), CSV and LaTeX (best \\textbf) renderings; a single row has no
    best."""
    best = [_best(rows, c) if len(rows) > 1 else None for c in range(len(COLUMNS))]
    headers = ["Method"] + [c[2] for c in COLUMNS]
    md = ["| " + " | ".join(headers) + " |", "|" + "---|" * len(headers)]
    csv = [",".join(headers)]
    tex = [r"\begin{tabular}{l" + "c" * len(COLUMNS) + "}", r"\toprule",
           " & ".join(headers).replace("%", r"\%") + r" \\", r"\midrule"]
    for name, values in rows:
        cells_md, cells_tex, cells_csv = [], [], []
        for c, value in enumerate(values):
            text = _fmt(value, COLUMNS[c][1])
            is_best = value is not None and best[c] is not None and abs(value - best[c]) < 1e-12
            cells_md.append(f"**{text}**" if is_best else text)
            cells_tex.append(rf"\textbf{{{text}}}" if is_best else text)
            cells_csv.append("" if value is None else f"{value:.6g}")
        md.append(f"| {name} | " + " | ".join(cells_md) + " |")
        csv.append(",".join([f'"{name}"', *cells_csv]))
        tex.append(" & ".join([name, *cells_tex]) + r" \\")
    tex += [r"\bottomrule", r"\end{tabular}"]
    return {"md": "\n".join(md) + "\n", "csv": "\n".join(csv) + "\n",
            "tex": "\n".join(tex) + "\n"}
