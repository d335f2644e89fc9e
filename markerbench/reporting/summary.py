"""The run summary, protocol notes and environment, as (label, value) pairs for the renderers."""

from __future__ import annotations

from typing import Any, Mapping

from markerbench.reporting import fmt

Item = tuple[str, str, bool]  # (label, value, render value as code)


def title(results: Mapping[str, Any]) -> str:
    """The report's heading: its datasets by title (a folder's dataset.json name), else by name."""
    names = [str(d.get("title") or d.get("name")) for d in _datasets(results) if d.get("title") or d.get("name")]
    if not names and (results.get("config") or {}).get("dataset"):
        names = [str(results["config"]["dataset"])]
    return "markerbench report" + (f" — {', '.join(names)}" if names else "")


def _datasets(results: Mapping[str, Any]) -> list[Mapping[str, Any]]:
    return [d for d in (results.get("datasets") or []) if isinstance(d, Mapping)]


def dataset_text(d: Mapping[str, Any]) -> str:
    parts = [f"version {d.get('version', fmt.DASH)}", f"seed {fmt.text(d.get('seed'))}"]
    if d.get("mode"):
        parts.append(f"mode {d['mode']}")
    if d.get("options"):
        parts.append(f"options {fmt.compact_json(d['options'])}")
    return f"{d.get('name')} ({', '.join(parts)})"


def run_items(results: Mapping[str, Any]) -> list[Item]:
    config = results.get("config") or {}
    env = results.get("environment") or {}
    items: list[Item] = [
        ("Created", fmt.text(results.get("created")), False),
        ("markerbench", fmt.text(results.get("markerbench_version")), False),
    ]
    if config.get("command"):
        items.append(("Command", fmt.one_line(config["command"]), True))
    if config.get("detectors"):
        items.append(("Detectors", ", ".join(map(str, config["detectors"])), False))
    datasets = _datasets(results)
    if datasets:
        items.append(("Dataset" + ("s" if len(datasets) > 1 else ""), "; ".join(map(dataset_text, datasets)), False))
    elif config.get("dataset"):
        items.append(("Dataset", str(config["dataset"]), False))
    if config.get("split"):
        items.append(("Split", str(config["split"]), False))
    items += [
        ("Test samples (n)", fmt.integer(config.get("n")), False),
        ("Tune samples", fmt.integer(config.get("tune_n")), False),
        ("Seed", fmt.text(config.get("seed")) if config.get("seed") is not None else "standard", False),
        ("Threads", fmt.text(config.get("threads") if config.get("threads") is not None else env.get("threads")), False),
        ("Timing pass", {True: "yes", False: "no (--no-fps)"}.get(config.get("fps"), fmt.DASH), False),
        ("Git commit", fmt.text(env.get("git_commit")), bool(env.get("git_commit"))),
    ]
    return items


_PROTOCOL_LABELS = {
    "matching_radius_px": "Matching radius",
    "threshold_rule": "Decision threshold",
    "rmse_definition": "RMSE",
    "coordinate_convention": "Coordinates",
    "negatives": "Negatives",
    "timing": "Timing",
    "accuracy_definition": "Accuracy",
    "oracle_rows": "Oracle rows",
    "threads": "Threads",
    "tuning": "Option tuning",
    "uncertainty": "Uncertainty",
}


def protocol_items(results: Mapping[str, Any]) -> list[Item]:
    protocol = results.get("protocol") or {}
    items: list[Item] = []
    for key, value in protocol.items():
        if key == "paper_differences":  # rendered as its own list
            continue
        label = _PROTOCOL_LABELS.get(key, key)
        if key == "matching_radius_px" and fmt.number(value) is not None:
            items.append((label, f"{fmt.number(value):g} px", False))
        else:
            items.append((label, fmt.one_line(fmt.text(value)), False))
    return items


_ENV_KEYS = ("python", "numpy", "opencv", "onnxruntime", "torch", "cpu", "threads", "git_commit", "platform")


def environment_items(results: Mapping[str, Any]) -> list[Item]:
    env = results.get("environment") or {}
    keys = [k for k in _ENV_KEYS if k in env] + [k for k in env if k not in _ENV_KEYS and k != "plugins"]
    return [(k, fmt.one_line(fmt.text(env[k])), False) for k in keys]


def plugin_items(results: Mapping[str, Any]) -> list[tuple[str, str]]:
    plugins = (results.get("environment") or {}).get("plugins") or []
    out = []
    for p in plugins:
        if isinstance(p, Mapping):
            out.append((str(p.get("name")), fmt.text(p.get("version"))))
        else:
            out.append((str(p), fmt.DASH))
    return out


def matching_radius(results: Mapping[str, Any], default: float = 4.0) -> float:
    r = fmt.number((results.get("protocol") or {}).get("matching_radius_px"))
    return r if r is not None and r > 0 else default


def coverage_text(results: Mapping[str, Any]) -> str:
    """One paragraph: the common subset and the dataset's Cramér–Rao bound, where known."""
    cov = results.get("coverage") or {}
    parts = []
    for d in cov.get("datasets") or []:
        text = (f"{d.get('dataset')} ({d.get('split')}): {d.get('n_common', 0):,} positives matched by every ok, "
                "non-oracle row")
        if d.get("crlb_axis_px") is not None:
            text += (f"; Cramér–Rao bound {d['crlb_axis_px']:.4f} px per axis (RMS over {d.get('crlb_n', 0):,} "
                     "test positives, nuisance parameters unknown)")
        parts.append(text + ".")
    if cov.get("skipped"):
        parts.append(str(cov["skipped"]) + ".")
    return " ".join(parts) or "No coverage data."
