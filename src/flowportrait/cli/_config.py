"""Config files and ``key=value`` overrides shared by the CLI commands.

A config file is JSON (``.json``) or TOML (``.toml``) with any of::

    preset = "default"            # or "reference", "thesis"
    masks = [[0, 0, 173, 33]]     # x, y, w, h (top-level keys come before the tables)
    fps = 30                      # used when the command line gives no --fps
    resize = [320, 240]           # used when the command line gives no --resize
    [detector]                    # DetectorConfig fields
    predict_every = 1
    [flow]
    name = "dis"
    params = { preset = "fast" }

A run's own ``summary.json`` is also a config file: its ``parameters`` block
reruns it exactly.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from ..errors import FlowPortraitError, InputError

__all__ = ["load_config_file", "parse_assignments", "build_run_config", "run_config_from_options",
           "detector_options"]


def detector_options(func):
    """The options every command that runs the detector shares (one table, one help text)."""
    import click

    options = [
        click.option("--preset", type=click.Choice(list(_preset_names())), default=None,
                     help="Detector preset [default: default]; vehicle: a camera on a moving vehicle."),
        click.option("--flow", "flow", default=None, help="Flow backend: farneback (default), dis, tvl1, file."),
        click.option("--flow-param", "flow_params", multiple=True, metavar="NAME=VALUE",
                     help="Flow backend parameter, e.g. preset=ultrafast (repeatable)."),
        click.option("--method", default=None, help="Window fit method: lsq (default), irls, linear, lm, cmaes."),
        click.option("--set", "sets", multiple=True, metavar="NAME=VALUE",
                     help="Any detector parameter (see summary.json), e.g. window=5 (repeatable)."),
        click.option("--mask", "masks", multiple=True, metavar="X,Y,W,H",
                     help="Rectangle (frame pixels) whose pixels contribute no flow (repeatable)."),
        click.option("--resize", default=None, metavar="WxH", help="Resize frames before the flow, e.g. 320x240."),
        click.option("--config", "config_file", type=click.Path(path_type=Path), default=None,
                     help="JSON/TOML config; a run's summary.json (or metrics.json) reruns its parameters."),
    ]
    for opt in reversed(options):
        func = opt(func)
    return func


def load_config_file(path) -> dict[str, Any]:
    p = Path(path)
    if not p.is_file():
        raise InputError(f"config file not found: {path}")
    try:
        text = p.read_bytes().decode("utf-8-sig")
    except OSError as exc:
        raise InputError(f"{path}: cannot read the config file: {exc.strerror or exc}") from None
    except UnicodeDecodeError as exc:
        raise InputError(f"{path}: not a text config file (byte {exc.start} is not UTF-8)") from None
    try:
        if p.suffix.lower() == ".toml":
            import tomllib

            doc = tomllib.loads(text)
        else:
            doc = json.loads(text)
    except Exception as exc:  # noqa: BLE001 - any parse error is the user's file
        raise InputError(f"{path}: cannot parse the config file: {_first_line(exc)}") from None
    if not isinstance(doc, dict):
        raise InputError(f"{path}: a config file must hold a table/object at the top level")
    if "parameters" in doc and isinstance(doc["parameters"], dict):  # a summary.json
        doc = doc["parameters"]
    allowed = {"preset", "detector", "flow", "masks", "fps", "resize"}
    unknown = sorted(set(doc) - allowed)
    if unknown:
        raise InputError(f"{path}: unknown key(s) {', '.join(unknown)}; allowed: {', '.join(sorted(allowed))}")
    _check_config_doc(doc, path)
    return doc


def _first_line(exc: BaseException) -> str:
    text = str(exc).strip().splitlines()
    return text[0][:200] if text else type(exc).__name__


def _check_config_doc(doc: dict[str, Any], path) -> None:
    """The types of a config file's values (their ranges are checked where they are used)."""
    def bad(key, want):
        raise InputError(f"{path}: `{key}` must be {want}, got {doc_value(key)!r}"[:400])

    def doc_value(key):
        cur: Any = doc
        for k in key.split("."):
            cur = cur.get(k) if isinstance(cur, dict) else None
        return cur

    if doc.get("preset") is not None and not isinstance(doc["preset"], str):
        bad("preset", "a preset name (a string)")
    if doc.get("detector") is not None and not isinstance(doc["detector"], dict):
        bad("detector", "a table of detector parameters")
    flow = doc.get("flow")
    if flow is not None:
        if not isinstance(flow, dict):
            bad("flow", "a table with `name` and `params`")
        if flow.get("name") is not None and not isinstance(flow["name"], str):
            bad("flow.name", "a flow backend name (a string)")
        if flow.get("params") is not None and not isinstance(flow["params"], dict):
            bad("flow.params", "a table of backend parameters")
        extra = sorted(set(flow) - {"name", "params"})
        if extra:
            raise InputError(f"{path}: unknown key(s) in `flow`: {', '.join(map(str, extra))}; allowed: name, params")
    masks = doc.get("masks")
    if masks is not None:
        if not isinstance(masks, list) or not all(isinstance(m, (list, str)) for m in masks):
            bad("masks", "a list of [x, y, w, h] rectangles")
        from ..io.video import parse_mask

        for m in masks:
            try:
                parse_mask(m)
            except FlowPortraitError as exc:
                raise InputError(f"{path}: `masks`: {exc}") from None
    fps = doc.get("fps")
    if fps is not None and (isinstance(fps, bool) or not isinstance(fps, (int, float))):
        bad("fps", "a number")
    resize = doc.get("resize")
    if resize is not None:
        from ..io.video import parse_resize

        try:
            parse_resize(resize)
        except FlowPortraitError as exc:
            raise InputError(f"{path}: {exc}") from None


def _parse_value(text: str):
    try:
        return json.loads(text)
    except ValueError:
        return text


def parse_assignments(items, what: str) -> dict[str, Any]:
    """``["a=1", "b=fast"]`` -> ``{"a": 1, "b": "fast"}`` (values parsed as JSON when they can be)."""
    out: dict[str, Any] = {}
    for item in items or ():
        if "=" not in item or not item.split("=", 1)[0].strip():
            raise FlowPortraitError(f"{what} must look like name=value, got {item!r}")
        k, v = item.split("=", 1)
        out[k.strip().replace("-", "_")] = _parse_value(v.strip())
    return out


def _preset_names():
    from ..detect.presets import PRESETS

    return PRESETS


def build_run_config(*, preset=None, config_file=None, overrides=None, flow=None, flow_params=None,
                     masks=None):
    """Combine preset, config file and CLI options (CLI wins) into (DetectorConfig, flow, params, masks)."""
    from ..detect.presets import DetectorConfig, get_preset

    doc = load_config_file(config_file) if config_file else {}
    base = preset or doc.get("preset") or "default"
    cfg = get_preset(base)
    d = cfg.to_dict()
    d.update(doc.get("detector", {}) or {})
    if doc.get("detector"):  # the file's own values, so that its errors name it
        try:
            DetectorConfig.from_dict(d)
        except FlowPortraitError as exc:
            raise InputError(f"{config_file}: {exc}") from None
    d.update(overrides or {})
    cfg = DetectorConfig.from_dict(d)
    fdoc = doc.get("flow", {}) or {}
    flow_name = flow or fdoc.get("name") or cfg.flow
    params = dict(fdoc.get("params", {}) or {}) if (flow is None or flow == fdoc.get("name")) else {}
    params.update(flow_params or {})
    from ..io.video import parse_mask

    all_masks = [parse_mask(m) for m in (doc.get("masks") or [])] + [tuple(m) for m in (masks or [])]
    return cfg, flow_name, params, all_masks


def run_config_from_options(*, preset, config_file, sets, method, flow, flow_params, masks, **options):
    """:func:`build_run_config` from the raw options that detect, evaluate and learn share.

    ``sets`` and ``flow_params`` are the ``NAME=VALUE`` strings of ``--set`` and
    ``--flow-param``, ``masks`` the ``X,Y,W,H`` strings of ``--mask``. ``method``
    and any further detector option given by keyword (``predict_every=...``)
    override the ``--set`` values when they are not None.
    """
    from ..io.video import parse_mask

    overrides = parse_assignments(sets, "--set")
    for name, value in {"method": method, **options}.items():
        if value is not None:
            overrides[name] = value
    return build_run_config(
        preset=preset, config_file=config_file, overrides=overrides, flow=flow,
        flow_params=parse_assignments(flow_params, "--flow-param"),
        masks=[parse_mask(m) for m in masks],
    )
