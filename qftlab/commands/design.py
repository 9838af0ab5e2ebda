"""``qftlab design``: evaluate (or automatically shape) a QFT design and print/plot the result;
``--export`` prints the controller as a python-control snippet, MATLAB text or JSON;
``--simulate`` runs it through its law on the three records beside the paper's controller and
passive-on (J1–J6)."""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path

from qftlab.commands._common import CliError

__all__ = ["add_parser", "run"]


def add_parser(subparsers) -> None:
    """Register the ``design`` subcommand."""
    p = subparsers.add_parser("design", help="QFT design: templates, bounds, loop analysis, auto shaping")
    src = p.add_mutually_exclusive_group()
    src.add_argument("--preset", help="paper-clipped | paper-model")
    src.add_argument("--file", help="design description (.json, .yaml or .yml)")
    p.add_argument("--auto", action="store_true", help="run automatic loop shaping")
    p.add_argument("--auto-prefilter", action="store_true",
                   help="design the prefilter for the tracking specs automatically")
    p.add_argument("--json", action="store_true", help="print the full design result as JSON")
    p.add_argument("--plot", metavar="OUT.html", help="write Nichols/validation charts as HTML")
    p.add_argument("--export", choices=("python", "matlab", "json"),
                   help="print only the controller: a control.TransferFunction snippet, MATLAB zpk/tf, JSON")
    p.add_argument("--simulate", action="store_true",
                   help="run the controller through its law on the three records (scale 0.4) beside the "
                        "paper's controller and passive-on, and print J1-J6")
    p.add_argument("--law", choices=("clipped-qft", "model-qft"),
                   help="the law for --simulate (default: the preset's)")
    p.set_defaults(func=run)


def _load(path: str) -> dict:

    fp = Path(path)
    try:
        text = fp.read_text(encoding="utf-8")
    except OSError as exc:
        raise CliError(f"--file: cannot read {path}: {exc.strerror}") from None
    try:
        if fp.suffix.lower() in (".yaml", ".yml"):
            import yaml

            data = yaml.safe_load(text)
        else:
            data = json.loads(text)
    except Exception as exc:  # noqa: BLE001 - any parse error becomes one line
        raise CliError(f"--file: cannot parse {path}: {str(exc).splitlines()[0]}") from None
    if not isinstance(data, dict):
        raise CliError(f"--file: {path} must hold a design object")
    return data


def _summary(res: dict) -> str:
    lines = [f"design {res['name']}: {res['n_template_points']} template points, "
             f"frequencies {', '.join(f'{f:g}' for f in res['frequencies_hz'])} Hz"]
    if res.get("controller") is None:
        lines.append("no controller given")
        return "\n".join(lines)
    c = res["controller"]
    lines.append(f"controller gain {c['gain']:.6g}, {len(c['zeros'])} zeros, {len(c['poles'])} poles, "
                 f"HF gain {c['hf_gain']:.6g}")
    for p in res["design_points"]:
        m = "unbounded" if p["margin_db"] is None else f"{p['margin_db']:+.2f} dB"
        lines.append(f"  {p['f_hz']:g} Hz: L0 {p['phase_deg']:.1f} deg {p['mag_db']:.2f} dB, margin {m}"
                     f" ({'in' if p['in_bounds'] else 'OUTSIDE'} bounds)")
    st = res["stability"]
    if st.get("checked"):
        lines.append(f"  stability: nominal {'stable' if st['nominal'] else 'UNSTABLE'}, "
                     f"{st['n_unstable_plants']} unstable template plants; "
                     f"Nyquist agrees: {st['checks_agree']}")
    for v in res["validation"]:
        ok = "ok" if v["ok"] else "VIOLATED"
        lines.append(f"  {v['spec']}: dense-grid worst margin {v['margin_db']} dB ({ok})")
    v = res["verdict"]
    tail = "" if v["ok"] else ": " + "; ".join(v["summary"])
    lines.append(f"verdict: {'OK' if v['ok'] else 'NOT OK'}{tail}")
    if "auto" in res:
        a = res["auto"]
        lines.append(f"auto: {a['message']} in {a['elapsed_s']:.2f} s")
    if "auto_prefilter" in res:
        a = res["auto_prefilter"]
        lines.append(f"auto prefilter: {a['message']} in {a['elapsed_s']:.2f} s "
                     f"(margin {a['recheck']['margin_db']:.2f} dB)")
    return "\n".join(lines)


def run(args) -> int:
    """Run ``qftlab design``."""
    from rt_engine.core.qft.design import evaluate_design
    from rt_engine.core.qft.plant import DesignError

    if args.file:
        desc = _load(args.file)
    elif args.preset:
        desc = {"preset": args.preset}
    else:
        raise CliError("need --preset NAME or --file PATH")
    if args.auto:
        desc["auto"] = desc.get("auto") or True
    if getattr(args, "auto_prefilter", False):
        desc["auto_prefilter"] = desc.get("auto_prefilter") or True
    try:
        res = evaluate_design(desc, clock=time.monotonic)
    except DesignError as exc:
        raise CliError(str(exc)) from None
    if args.export:
        from rt_engine.core.qft.export import export_controller

        if res.get("controller") is None:
            raise CliError("--export: the design has no controller (give one, or --auto)")
        sys.stdout.write(export_controller(res["controller"], args.export))
        return 0
    if args.plot:
        from qftlab.nichols import write_html

        try:
            write_html(res, args.plot)
        except OSError as exc:
            raise CliError(f"--plot: cannot write {args.plot}: {exc.strerror}") from None
    if args.simulate:
        res["time_domain"] = _time_domain(res, args.law)
    if args.json:
        json.dump(res, sys.stdout, allow_nan=False)
        sys.stdout.write("\n")
    else:
        print(_summary(res))
        if args.simulate:
            print(_time_table(res["time_domain"]))
    return 0


_RECORDS = ("elcentro", "lomaprieta", "northridge")
_J = ("J1", "J2", "J3", "J4", "J5", "J6")


def _time_domain(res: dict, law: str | None) -> dict:
    """J1–J6 of the design's controller, the paper's controller of the same law and passive-on on
    the three records at scale 0.4 (the simulator, MODEL.md's defaults otherwise)."""
    from rt_engine.core.model.ground_motion import load_record
    from rt_engine.core.params import SimulationParams
    from rt_engine.core.qft.presets import LAW_OF
    from rt_engine.core.simulate import simulate

    law = law or LAW_OF.get(res.get("preset") or "")
    if law is None:
        raise CliError("--simulate: no law for this design; give --law clipped-qft|model-qft")
    c = res.get("controller")
    if c is None or not c.get("gain"):
        raise CliError("--simulate: the design's controller is G = 0 (no feedback): nothing to simulate")
    if c.get("delay"):
        raise CliError("--simulate: the simulator's controllers are delay-free; remove controller.delay")
    tf = {"gain": c["gain"], "zeros": c["zeros"], "poles": c["poles"]}
    paper = "Eq 39" if law == "clipped-qft" else "Eq 50"
    runs = (("design", law, tf), (f"paper {paper}", law, None), ("passive-on", "passive-on", None))
    rows = []
    for rec in _RECORDS:
        record = load_record(rec, 0.4)
        for label, ctrl, ctf in runs:
            try:
                params = SimulationParams(controller=ctrl, controller_tf=ctf)
                r = simulate(record, params, clock=time.monotonic)
            except ValueError as exc:
                raise CliError(f"--simulate: {exc}") from None
            rows.append({"record": rec, "controller": label, "law": ctrl,
                         "indices": {k: float(r.indices[k]) for k in _J}})
    return {"law": law, "scale": 0.4, "rows": rows}


def _time_table(td: dict) -> str:
    lines = [f"time domain ({td['law']}, scale {td['scale']:g}): J3 in cm, J4 in m/s², J6 in N",
             f"{'record':11s} {'controller':14s}" + "".join(f"{k:>9s}" for k in _J)]
    for r in td["rows"]:
        cells = "".join(f"{r['indices'][k]:9.3f}" for k in _J)
        lines.append(f"{r['record']:11s} {r['controller']:14s}{cells}")
    return "\n".join(lines)
