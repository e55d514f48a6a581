"""compile_aspect: scene + profile + aspect -> DeviceProgram, in fixed point.

The planner (``plan``) decides the evaluations and where they run; this module fills their
LUTs.  It walks the evaluations in order over the scene's distinct bank-code tuples
(``prepare``), so each evaluation knows exactly which input codes and ALU results its
pixels reach: scales fill the 13-bit ALU with the reachable range, 8-bit intermediates are
spent on values that occur, and the care masks tell the diff which entries matter.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from types import SimpleNamespace
from typing import Any

import numpy as np

from protocol.commands import AluOp, DisplayMode, Route, Source
from protocol.profile import Profile
from station.aspect import Aspect
from station.compiler import luts as L
from station.compiler.plan import NodeSpec, Schedule, plan_or_explain
from station.compiler.prepare import PreparedScene, prepare_scene
from station.compiler.program import (
    DeviceProgram,
    DisplayConfig,
    PassSpec,
    PathConfig,
    ProcessorConfig,
    Step,
)
from station.errors import PlanError
from station.physics.atmosphere import Atmosphere
from station.physics.lighting import Lighting
from station.physics.reference import render_radiance
from station.physics.tone import ToneCurve

__all__ = ["compile_aspect", "frame_for"]


def frame_for(scene: Any, profile: Profile) -> tuple[int, int]:
    """(height, width) of the device frame for a scene: the profile's, or larger if allowed."""
    h, w = np.asarray(scene.attributes.mask).shape
    if h <= profile.height and w <= profile.width:
        return profile.height, profile.width
    if h <= profile.max_height and w <= profile.max_width:
        return max(h, profile.height), max(w, profile.width)
    raise PlanError(
        f"scene of {w}x{h} pixels does not fit profile {profile.name} "
        f"(frame {profile.width}x{profile.height}, at most {profile.max_width}x"
        f"{profile.max_height}): crop or resample the DEM to at most that size, or use a "
        "profile with a larger frame (extended: up to 4096x4096)"
    )


@dataclass
class _Ctx:
    prep: PreparedScene
    tone: ToneCurve
    sun: np.ndarray
    direct: float
    colour: tuple[float, float, float]
    horizon: tuple[float, float, float]  # I_k00 * sky
    scattering: tuple[float, float, float]
    sky_dn: np.ndarray  # (3,) DN of a sky pixel
    n_in: int
    tuples: Any
    codes: dict[str, np.ndarray]  # per node: output code per tuple
    tables: dict[str, tuple[np.ndarray, np.ndarray]]  # per node: decoded (value, kind)
    reach: dict[str, tuple[np.ndarray, np.ndarray]]  # source -> (any pixel, terrain) codes
    terrain: np.ndarray  # (n,) bool: tuples of terrain pixels
    terrain_idx: np.ndarray  # their indices


def _sky_dn(aspect: Aspect, lighting: Lighting, atm: Atmosphere | None,
            tone: ToneCurve) -> np.ndarray:
    """What the reference shows on a sky pixel (black when clear, horizon in haze)."""
    attrs = SimpleNamespace(normals=np.array([[[0.0, 0.0, 1.0]]]), albedo=np.zeros((1, 1, 3)),
                            depth=np.zeros((1, 1)), mask=np.zeros((1, 1), bool))
    rad = render_radiance(attrs, lighting, atm,  # type: ignore[arg-type]
                          "constant", aspect.albedo_colour(), aspect.shading)
    return tone.apply(rad)[0, 0]


def compile_aspect(scene: Any, profile: Profile, aspect: Aspect,
                   tone: ToneCurve | None = None) -> DeviceProgram:
    """The device program that shows ``aspect`` of ``scene`` on a device with ``profile``.

    Raises
    ------
    PlanError
        The request does not fit the profile (the message says what would), the scene is
        larger than any frame the profile allows, or the scene lacks a bank it needs.
    """
    tone = tone or ToneCurve()
    frame = frame_for(scene, profile)
    prep = prepare_scene(scene, frame)
    photo = aspect.albedo == "photo"
    if photo and not all(f"albedo_{c}" in prep.banks for c in "rgb"):
        raise PlanError("the scene has no albedo banks (it was built with a constant albedo); "
                        "use --albedo constant or build the scene from a photograph")
    if aspect.shading and prep.kind == "pair" and not profile.bank_pairs:
        raise PlanError(f"coding pair88 needs bank-pair addressing, which profile {profile.name} "
                        "lacks: use the extended profile, or coding palette/linear3")
    atm = aspect.atmosphere()
    hazy = atm is not None and not atm.is_clear
    if hazy and "depth" not in prep.banks:
        raise PlanError("haze needs a depth bank, and the scene has none")
    nodes, sched = plan_or_explain(prep.kind, photo, hazy, aspect.monochrome, aspect.method,
                                   profile.processors, profile.banks, profile.name,
                                   aspect.shading,
                                   "depth" if aspect.shading or photo or hazy else _mask_bank(prep))
    lighting = aspect.lighting()
    scene_names = tuple(sched.scene_banks)
    sky = lighting.sky
    ctx = _Ctx(
        prep=prep, tone=tone, sun=np.asarray(lighting.sun),
        direct=lighting.direct, colour=aspect.albedo_colour(),
        horizon=(atm.horizon[0] * sky, atm.horizon[1] * sky, atm.horizon[2] * sky) if atm
        else (0.0, 0.0, 0.0),
        scattering=atm.scattering if atm else (0.0, 0.0, 0.0),
        sky_dn=_sky_dn(aspect, lighting, atm, tone),
        n_in=max(profile.input_lut_entries, profile.pair_lut_entries),
        tuples=prep.tuples(scene_names), codes={}, tables={}, reach={},
        terrain=np.zeros(0, bool), terrain_idx=np.zeros(0, np.intp),
    )
    ctx.terrain = ~ctx.tuples.sky & (ctx.tuples.weight > 0)
    ctx.terrain_idx = np.flatnonzero(ctx.terrain)
    configs = {n.name: _build(n, ctx, sched) for n in nodes}
    return _assemble(scene, nodes, sched, configs, prep, aspect, photo, hazy)


def _mask_bank(prep: PreparedScene) -> str:
    """The one bank a constant albedo without shading or haze reads to find the sky."""
    if "depth" in prep.banks:
        return "depth"
    single = {"single": "orient", "linear3": "nz"}.get(prep.kind)
    if single is None:  # a bank pair reserves its sky address in neither bank alone
        raise PlanError("a constant albedo without shading needs one bank that marks the sky "
                        "(a depth bank, or an orientation coding other than pair88)")
    return single


# ------------------------------------------------------------------ per-evaluation LUTs


def _path(src: tuple[str, ...], ctx: _Ctx) -> tuple[np.ndarray, str]:
    """(input code per tuple, what it is) for one input of an evaluation."""
    t = ctx.tuples.codes
    if src[0] == "bank":
        return t[src[1]], src[1]
    if src[0] == "pair":
        return t["n_hi"] * 256 + t["n_lo"], "pair"
    if src[0] == "node":
        return ctx.codes[src[1]], "node:" + src[1]
    # An unused path still reads a bank (the evaluation's first): its LUT must hold 0 there.
    return t[src[1]], "none"


def _reach(codes: np.ndarray, n: int) -> np.ndarray:
    r = np.zeros(n, dtype=bool)
    r[codes] = True
    return r


def _reaches(key: str, codes: np.ndarray, n: int, ctx: _Ctx) -> tuple[np.ndarray, np.ndarray]:
    """(codes any pixel reaches, codes terrain reaches) of one input; bank ones cached."""
    hit = ctx.reach.get(key)
    if hit is not None:
        return hit
    cache = ctx.prep.reach_cache
    ckey = (tuple(sorted(ctx.tuples.codes)), key)
    if not key.startswith("node:") and ckey in cache:
        hit = cache[ckey]
    else:
        hit = (_reach(codes, n), _reach(np.take(codes, ctx.terrain_idx), n))
        if not key.startswith("node:"):
            cache[ckey] = hit
    ctx.reach[key] = hit
    return hit


def _output_reach(name: str, code: np.ndarray, r: np.ndarray, ctx: _Ctx) -> np.ndarray:
    """Reachable ALU results (``r``: offset indices) of an evaluation; records which output
    codes its readers get."""
    n_out = L.ALU_MAX - L.ALU_MIN + 1
    r_all = _reach(r, n_out)
    r_ter = _reach(np.take(r, ctx.terrain_idx), n_out)
    c_all, c_ter = np.zeros(256, bool), np.zeros(256, bool)
    c_all[code[r_all]] = True
    c_ter[code[r_ter]] = True
    ctx.reach["node:" + name] = (c_all, c_ter)
    return r_all


def _kinds(what: str, ctx: _Ctx, n: int) -> np.ndarray:
    k = np.zeros(n, dtype=np.int8)
    if what.startswith("node:"):
        return ctx.tables[what[5:]][1]
    if what == "none":
        return k
    k[ctx.prep.sky_code[what]] = L.SKY
    return k


def _pad_bool(mask: np.ndarray, n: int) -> np.ndarray:
    out = np.zeros(n, dtype=bool)
    out[: len(mask)] = mask
    return out


def _pad(lut: np.ndarray, n: int) -> np.ndarray:
    out = np.zeros(n, dtype=np.int16)
    out[: len(lut)] = lut
    return out


def _shading(what: str, ctx: _Ctx) -> np.ndarray:
    """Shading ``clip(S.N, 0, 1)`` of every orientation code (bank or pair address)."""
    normals = ctx.prep.values["pair" if what == "pair" else "orient"]
    decoded = np.clip(normals @ ctx.sun, 0.0, 1.0)
    if ctx.prep.spread is not None:
        return ctx.prep.spread.minimax(ctx.sun, decoded)
    return decoded


def _build(node: NodeSpec, ctx: _Ctx, sched: Schedule) -> ProcessorConfig:
    if node.kind == "table":
        return _build_table(node, ctx, sched)
    ca, wa = _path(node.a, ctx)
    cb, wb = _path(node.b if node.b[0] != "none" else ("none", node.banks_read()[0]), ctx)
    na = 65536 if wa == "pair" else 256
    nb = 256
    ka, kb = _kinds(wa, ctx, na), _kinds(wb, ctx, nb)
    terrain = ctx.terrain
    key_b = wb if wb != "none" else node.banks_read()[0]
    (care_a, ra), (care_b, rb) = _reaches(wa, ca, na, ctx), _reaches(key_b, cb, nb, ctx)
    vals = ctx.prep.values
    k = 1 if node.channel is None else node.channel
    s = ctx.sun
    layout: L.Layout
    post: Any
    if node.kind in ("shade", "final"):
        if node.kind == "shade":
            va, vb = np.clip(_shading(wa, ctx), 0.0, 1.0), np.zeros(nb)
        else:
            va, vb = ctx.tables[node.a[1]][0], s[2] * vals["nz"]
        # The direct-light scale goes into the input LUTs with the sun, so the output LUTs
        # of a constant albedo stay the same through sunset too (a twilight move: 0.5 KB).
        va, vb = ctx.direct * va, ctx.direct * vb
        lut_a, lut_b, layout = L.linear_luts(va, ka, vb, kb, L.SHADE_SCALE, L.SHADE_OFFSET)

        def post(r: np.ndarray) -> np.ndarray:
            return np.clip(layout.value(r), 0.0, 1.0)

        reach_x = np.clip(va[ra].max(initial=0.0) + vb[rb].max(initial=0.0), 0.0, 1.0)
        xmax = float(reach_x)
        colour = np.asarray(ctx.colour)
    elif node.kind == "partial":
        va, vb = s[0] * vals["nx"], s[1] * vals["ny"]
        t = va[ca] + vb[cb]
        tmax = float(np.abs(t[terrain]).max(initial=0.0))
        scale = 4000.0 / max(tmax, 1e-6)
        lut_a, lut_b, layout = L.linear_luts(va, ka, vb, kb, scale)
        r = _alu(lut_a, lut_b, ca, cb, 0)
        code, dec = L.partial_quantizer(r[terrain] + L.ALU_MIN, ctx.tuples.weight[terrain],
                                        t[terrain])
        out = np.broadcast_to(code, (3, code.size)).copy()
        ctx.tables[node.name] = (dec, np.zeros(256, dtype=np.int8))
        ctx.codes[node.name] = np.take(code.astype(np.intp), r)
        care_out = _output_reach(node.name, code, r, ctx)
        return _config(node, sched, ctx, (lut_a, lut_b), AluOp.ADD, 0, out, (care_a, care_b),
                       care_out)
    elif node.kind == "mult":
        if wa.startswith("node:"):
            xa, gain = ctx.tables[wa[5:]][0], 1.0
        else:
            xa, gain = np.maximum(_shading(wa, ctx), 0.0), ctx.direct
        xb = vals[node.b[1]]
        lut_a, lut_b, layout = L.log_luts(xa, ka, ra, xb, kb, rb)

        def post(r: np.ndarray) -> np.ndarray:
            return gain * layout.value(r)

        xmax = gain * layout.xmax
        colour = np.ones(3)
    elif node.kind == "haze":
        if wa.startswith("node:"):
            x = ctx.tables[wa[5:]][0]
            src_kind = next(n for n in ("shade", "final", "mult") if wa[5:].startswith(n))
            i1 = ctx.colour[k] * x if src_kind != "mult" else x
        else:  # case 2: I' = R_k, the albedo coding's value of each code (no intermediate)
            i1 = vals[wa]
        h = ctx.horizon[k]
        lut_a, lut_b, layout = L.haze_luts(i1 - h, ka, ra, vals["depth"], kb, rb,
                                           ctx.scattering[k])

        def post(r: np.ndarray) -> np.ndarray:
            return h + layout.value(r)

        xmax, colour = 1.0, np.ones(3)
    else:  # pragma: no cover - the planner makes only these kinds
        raise AssertionError(node.kind)
    r = _alu(lut_a, lut_b, ca, cb, layout.shift)
    rv = L.alu_values()
    base = post(rv)
    if node.channels:  # displayed: radiance -> DN through the tone curve, sky reserved
        rad = colour[:, None] * base[None, :]
        if node.channel is not None:
            rad[:] = rad[node.channel]
        out = L.to_uint8(ctx.tone.apply(rad))
        sky = ctx.sky_dn if node.channel is None else np.full(3, ctx.sky_dn[node.channel])
        out[:, -1] = L.to_uint8(sky)
        care_out = _reach(r, L.ALU_MAX - L.ALU_MIN + 1)
    else:  # an 8-bit intermediate for the next evaluation
        enc = L.IntermediateCode(max(xmax, 0.0), ctx.tone.gamma)
        code = enc.encode(base)
        code[-1] = enc.SKY_CODE
        out = np.broadcast_to(code, (3, code.size)).copy()
        ctx.tables[node.name] = enc.decode()
        ctx.codes[node.name] = np.take(code.astype(np.intp), r)
        care_out = _output_reach(node.name, code, r, ctx)
    # A displayed linear shading has output LUTs that do not depend on the sun: send them
    # whole once, so a later sun move (reaching other ALU results) needs no output LUT.
    full = node.kind in ("shade", "final") and bool(node.channels)
    return _config(node, sched, ctx, (lut_a, lut_b), AluOp.ADD, layout.shift, out,
                   (care_a, care_b), care_out, full)


def _build_table(node: NodeSpec, ctx: _Ctx, sched: Schedule) -> ProcessorConfig:
    """Case 2 as a function of one bank's code, exact per code (see ``plan``).

    Path A sends each code to its own ALU result (its code; the sky code to ``alu_max``),
    path B holds 0, and the output LUTs hold the displayed value of each code: the haze of a
    constant albedo at the code's depth, an albedo code's value, or the constant albedo.
    """
    bank = node.a[1]
    codes = ctx.tuples.codes[bank]
    ka = _kinds(bank, ctx, 256)
    care, _ = _reaches(bank, codes, 256, ctx)
    lut_a, lut_b = L.table_luts(ka)
    value = ctx.prep.values[bank]  # per code: metres, albedo, or (orientation) unused
    colour = np.asarray(ctx.colour, dtype=np.float64)
    if bank == "depth":  # I''_k = I_k00 + (R_k - I_k00) exp(-Z_k D), in float64 per code
        h = np.asarray(ctx.horizon, dtype=np.float64)[:, None]
        z = np.asarray(ctx.scattering, dtype=np.float64)[:, None]
        with np.errstate(over="ignore", invalid="ignore"):
            t = np.exp(-z * np.maximum(value, 0.0)[None, :])
        rad = h + (colour[:, None] - h) * np.nan_to_num(t, nan=0.0)
    elif bank.startswith("albedo_"):  # I' = R_k of the code (grey: in every channel)
        rad = np.broadcast_to(value, (3, value.size)).copy()
    else:  # a constant albedo: the bank only tells terrain from sky
        rad = np.broadcast_to(colour[:, None], (3, len(ka))).copy()
    if node.channel is not None:
        rad[:] = rad[node.channel]
    r = _alu(lut_a, lut_b, codes, codes, 0)
    n_out = L.ALU_MAX - L.ALU_MIN + 1
    out = np.zeros((3, n_out), dtype=np.uint8)
    out[:, L.table_index(np.arange(rad.shape[1]))] = L.to_uint8(ctx.tone.apply(rad))
    sky = ctx.sky_dn if node.channel is None else np.full(3, ctx.sky_dn[node.channel])
    out[:, -1] = L.to_uint8(sky)
    return _config(node, sched, ctx, (lut_a, lut_b), AluOp.ADD, 0, out, (care, care),
                   _reach(r, n_out))


def _alu(lut_a: np.ndarray, lut_b: np.ndarray, ca: np.ndarray, cb: np.ndarray,
         shift: int) -> np.ndarray:
    """The datapath of SPEC section 1 on code tuples: ``sat13((A[a] + B[b]) >> shift)``,
    returned as the output-LUT index ``r - alu_min``."""
    s = np.take(lut_a.astype(np.int32), ca)
    s += np.take(lut_b.astype(np.int32), cb)
    if shift:
        np.right_shift(s, shift, out=s)
    np.clip(s, L.ALU_MIN, L.ALU_MAX, out=s)
    s -= L.ALU_MIN
    return s


def _config(node: NodeSpec, sched: Schedule, ctx: _Ctx, lut: tuple[np.ndarray, np.ndarray],
            op: AluOp, shift: int, out: np.ndarray, care: tuple[np.ndarray, np.ndarray],
            care_out: np.ndarray, full_out: bool = False) -> ProcessorConfig:
    n = ctx.n_in
    paths = []
    for src in sched.sources[node.name]:
        if src[0] == "bank":
            paths.append(PathConfig(Source.BANK, src[1]))
        elif src[0] == "pair":
            paths.append(PathConfig(Source.BANK_PAIR, src[1], src[2]))
        else:
            paths.append(PathConfig(Source.PREVIOUS, 0))
    care_in = (_pad_bool(care[0], n), _pad_bool(care[1], n))
    if full_out:
        care_out = np.ones_like(care_out)
    # Only what is read matters: all three channels of the live display, else the one
    # channel a pass writes back or the next processor reads (PREVIOUS channel 0).
    live = sched.live is not None and sched.live[1] == node.name
    route, channel, bank = Route.DISPLAY, 0, 0
    if node.name in sched.writes:
        route, bank = Route.WRITEBACK, sched.writes[node.name]
        channel = 0 if (not node.channels or sched.display_banks is not None
                        and len(set(sched.display_banks)) == 1) else node.channels[0]
    return ProcessorConfig(
        paths=(paths[0], paths[1]), luts_in=(_pad(lut[0], n), _pad(lut[1], n)),
        care_in=care_in, op=op, shift=shift, luts_out=np.ascontiguousarray(out),
        care_out=care_out, route=route, channel=channel, bank=bank, label=node.name,
        out_channels=(0, 1, 2) if live else (channel,),
    )


# ------------------------------------------------------------------ the program


def _assemble(scene: Any, nodes: list[NodeSpec], sched: Schedule,
              configs: dict[str, ProcessorConfig], prep: PreparedScene, aspect: Aspect,
              photo: bool, hazy: bool) -> DeviceProgram:
    by_name = {n.name: n for n in nodes}
    meta = getattr(scene, "meta", None) or {}
    coding_name = str(meta.get("orientation") or {"single": "single-bank", "pair": "pair88"}
                      .get(prep.kind, prep.kind))
    steps: list[Step] = []
    for s in sched.steps:
        procs = {p: configs[name] for p, name in s.procs.items()}
        passes = []
        for proc, bank, _channel in s.passes:
            name = s.procs[proc]
            cascade = by_name[name].node_input() is not None and (
                by_name[name].node_input(), name) in sched.cascade_edges
            units = [s.procs[proc - 1], name] if cascade else [name]
            reads: set[int] = set()
            for u in units:
                for kind, b1, b2 in sched.sources[u]:
                    if kind == "bank":
                        reads.add(b1)
                    elif kind == "pair":
                        reads |= {b1, b2}
            passes.append(PassSpec(proc, bank, tuple(sorted(reads)), cascade, label=name))
        steps.append(Step(procs, passes))
    if sched.live is not None:
        display = DisplayConfig(DisplayMode.LIVE, sched.live[0])
    else:
        assert sched.display_banks is not None
        display = DisplayConfig(DisplayMode.BANKS, 0, sched.display_banks)
    steps[-1].display = display
    banks = {sched.bank_index[b]: prep.banks[b] for b in sched.scene_banks}
    digest = {sched.bank_index[b]: prep.digest[b] for b in sched.scene_banks}
    notes = []
    if any(n.channel is not None for n in nodes):
        notes.append("colour: one evaluation per channel, written back into three display "
                     "banks shown as BANKS(r, g, b)")
    if sched.aliased:
        notes.append("over budget: " + ", ".join(sched.aliased) + " written into the display "
                     "bank its haze pass then overwrites (a haze change re-runs it)")
    if sched.display_sets is not None:
        notes.append("atomic: double-buffered display banks {} and {}: an update writes every "
                     "channel into the set not shown, then one commit switches the display "
                     "(a picture change re-runs all three display passes, even for channels "
                     "that did not change, plus one commit)".format(*sched.display_sets))
    elif sched.atomic_note:
        notes.append(sched.atomic_note)
    merged = {b: n for b, n in prep.merged.items() if b in sched.scene_banks}
    if merged:
        notes.append("codes merged to reserve a sky code: " + ", ".join(
            f"{b}: {n} px" for b, n in merged.items()))
    plan = {
        "coding": coding_name,
        "method": sched.method,
        "evaluations": [n.name for n in nodes],
        "passes": [p.label for s in steps for p in s.passes],
        "steps": len(steps),
        "cascade": sorted(f"{a}->{b}" for a, b in sched.cascade_edges),
        "banks": {name: idx for name, idx in sorted(sched.bank_index.items(), key=lambda x: x[1])},
        "display": f"LIVE {display.processor}" if display.mode == DisplayMode.LIVE
        else "BANKS {} {} {}".format(*display.banks),
        "banks_used": sched.banks_used,
        "atomic": sched.atomic,
        "display_sets": [list(x) for x in sched.display_sets] if sched.display_sets else None,
        "albedo": "photo" if photo else "constant",
        "haze": hazy,
        "monochrome": aspect.monochrome,
        "shading": aspect.shading,
        "frame": [prep.frame[1], prep.frame[0]],
        "notes": notes,
    }
    if math.isinf(aspect.visibility_km):
        plan["visibility_km"] = "inf"
    return DeviceProgram(frame=prep.frame, region=(prep.height, prep.width), banks=banks,
                         bank_digest=digest, steps=steps, display=display, plan=plan,
                         display_sets=sched.display_sets)
