"""compile_aspect: scene + profile + aspect -> DeviceProgram, in fixed point.

The planner (``plan``) decides the evaluations and where they run; this module fills their
LUTs.  It walks the evaluations in order over the scene's distinct bank-code tuples
(``prepare``), so each evaluation knows exactly which input codes and output levels its
pixels reach: scales fill the output LUT's levels with the reachable range, 8-bit
intermediates are spent on values that occur, and the care masks tell the diff which entries
matter.  Every width and size comes from the profile (``luts.Datapath``).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from protocol.commands import AluOp, DisplayMode, Route, Source
from protocol.profile import Profile
from station.aspect import Aspect
from station.compiler import luts as L
from station.compiler.plan import (
    PAIR_BANKS,
    BankInput,
    Input,
    NodeInput,
    NodeKind,
    NodeSpec,
    NoInput,
    PairInput,
    Schedule,
    cascaded_from,
    plan_or_explain,
)
from station.compiler.prepare import PreparedScene, Tuples, prepare_scene
from station.compiler.program import (
    Alternative,
    DeviceProgram,
    DisplayConfig,
    PassSpec,
    Plan,
    ProcessorConfig,
    ShadowPlan,
    Step,
    SunMask,
)
from station.errors import PlanError
from station.physics.atmosphere import Atmosphere
from station.physics.lighting import Lighting
from station.physics.reference import render_radiance
from station.physics.shadows import SUN_RADIUS_DEG, bracket, light_weights
from station.physics.tone import ToneCurve
from station.scene.bundle import SceneBundle
from station.scene.codings import OrientationKind
from station.scene.horizon import SKYVIEW_BANK, HorizonCoding, sector_bank, sector_banks, sector_of

__all__ = ["compile_aspect", "frame_for"]

Floats = npt.NDArray[np.float64]
Ints = npt.NDArray[np.intp]
Bools = npt.NDArray[np.bool_]
Kinds = npt.NDArray[np.int8]
U8 = npt.NDArray[np.uint8]
I16 = npt.NDArray[np.int16]


def frame_for(scene: SceneBundle, profile: Profile) -> tuple[int, int]:
    """(height, width) of the device frame for a scene: the profile's, or larger if allowed."""
    h, w = scene.shape
    if h <= profile.height and w <= profile.width:
        return profile.height, profile.width
    if h <= profile.max_height and w <= profile.max_width:
        return max(h, profile.height), max(w, profile.width)
    raise PlanError(
        f"scene of {w}x{h} pixels does not fit profile {profile.name} "
        f"(frame {profile.width}x{profile.height}, at most {profile.max_width}x"
        f"{profile.max_height}): crop or resample the DEM to at most that size, or use a "
        "profile with a larger frame (extended: up to 4096x4096)",
        alternatives=(Alternative.SMALLER_SCENE, Alternative.LARGER_FRAME),
    )


@dataclass
class _Ctx:
    dp: L.Datapath
    prep: PreparedScene
    tone: ToneCurve
    sun: Floats
    direct: float
    colour: tuple[float, float, float]
    horizon: tuple[float, float, float]  # I_k00 * sky
    scattering: tuple[float, float, float]
    sky_dn: Floats  # (3,) DN of a sky pixel
    tuples: Tuples
    kinds: dict[str, NodeKind]  # what each evaluation computes
    codes: dict[str, Ints]  # per node: output code per tuple
    tables: dict[str, tuple[Floats, Kinds]]  # per node: decoded (value, kind)
    reach: dict[Input, tuple[Bools, Bools]]  # source -> (any pixel, terrain) codes
    terrain: Bools  # (n,) bool: tuples of terrain pixels
    terrain_idx: Ints  # their indices
    sun_elevation: float = 90.0  # apparent, degrees (the shadow test)
    sky: float = 1.0  # the lighting model's sky scale (sky light)
    weight_b: float = 0.5  # the weight of the horizon bank on the sunlit evaluation's path B
    #: the sunlit evaluation's input LUTs, shift and output code per entry (the shadow mask)
    sunlit: tuple[I16, I16, int, U8] | None = None
    sun_mask: SunMask | None = None  # set by the shadow evaluation


def _sky_dn(aspect: Aspect, lighting: Lighting, atm: Atmosphere | None, tone: ToneCurve) -> Floats:
    """What the reference shows on a sky pixel (black when clear, horizon in haze)."""
    rad = render_radiance(
        np.array([[[0.0, 0.0, 1.0]]]),
        None,
        np.zeros((1, 1)),
        np.zeros((1, 1), bool),
        lighting=lighting,
        atmosphere=atm,
        constant_albedo=aspect.albedo_colour(),
        shading=aspect.shading,
    )
    dn: Floats = tone.apply(rad)[0, 0]
    return dn


def compile_aspect(
    scene: SceneBundle, profile: Profile, aspect: Aspect, tone: ToneCurve | None = None
) -> DeviceProgram:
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
        raise PlanError(
            "the scene has no albedo banks (it was built with a constant albedo); "
            "use --albedo constant or build the scene from a photograph",
            alternatives=(Alternative.CONSTANT_ALBEDO, Alternative.PHOTO_SCENE),
        )
    if aspect.shading and prep.kind == OrientationKind.PAIR and not profile.bank_pairs:
        raise PlanError(
            f"coding pair88 needs bank-pair addressing, which profile {profile.name} "
            "lacks: use the extended profile, or coding palette/linear3",
            alternatives=(
                Alternative.BANK_PAIRS,
                Alternative.CODING_SINGLE,
                Alternative.CODING_LINEAR3,
            ),
        )
    atm = aspect.atmosphere()
    hazy = atm is not None and not atm.is_clear
    if hazy and "depth" not in prep.banks:
        raise PlanError("haze needs a depth bank, and the scene has none")
    shadow = _shadow_plan(scene, aspect)
    nodes, sched = plan_or_explain(
        prep.kind,
        photo,
        hazy,
        aspect.monochrome,
        aspect.method,
        profile.processors,
        profile.banks,
        profile.name,
        aspect.shading,
        "depth" if aspect.shading or photo or hazy else _mask_bank(prep),
        shadow.banks if shadow is not None else None,
        shadow is not None and shadow.skylight,
    )
    lighting = aspect.lighting()
    scene_names = tuple(sched.scene_banks)
    sky = lighting.sky
    tuples = prep.tuples(scene_names)
    terrain = ~tuples.sky & (tuples.weight > 0)
    ctx = _Ctx(
        dp=L.Datapath.of(profile),
        prep=prep,
        tone=tone,
        # No direct light (sun below the fade zone): the picture does not depend on the
        # sun's direction, so one fixed direction keeps a night sun move free (no LUTs, passes).
        sun=np.asarray(lighting.sun) if lighting.direct > 0.0 else np.array([0.0, 0.0, 1.0]),
        direct=lighting.direct,
        colour=aspect.albedo_colour(),
        horizon=(atm.horizon[0] * sky, atm.horizon[1] * sky, atm.horizon[2] * sky)
        if atm
        else (0.0, 0.0, 0.0),
        scattering=atm.scattering if atm else (0.0, 0.0, 0.0),
        sky_dn=_sky_dn(aspect, lighting, atm, tone),
        tuples=tuples,
        kinds={n.name: n.kind for n in nodes},
        codes={},
        tables={},
        reach={},
        terrain=terrain,
        terrain_idx=np.flatnonzero(terrain),
        sun_elevation=aspect.sun()[1],
        sky=sky,
        weight_b=_weight_b(shadow) if shadow is not None else 0.5,
    )
    configs = {n.name: _build(n, ctx, sched) for n in nodes}
    program = _assemble(scene, nodes, sched, configs, prep, aspect, photo, hazy, shadow)
    program.sun_mask = ctx.sun_mask
    return program


def _shadow_plan(scene: SceneBundle, aspect: Aspect) -> ShadowPlan | None:
    """Which horizon banks (if any) the aspect needs; PlanError if the scene has none.

    The banks of the two sectors whose centres bracket the sun's azimuth, the even-numbered
    one on path A of the sunlit evaluation (``_slots``): a sun move within the bracket loads
    none and a move into the next loads one. None when the direct light is off (night) or
    the sun's lower limb stands above the highest horizon of both sectors (no cell can be
    shadowed).
    """
    if not aspect.shading or not (aspect.shadows or aspect.skylight):
        return None
    sectors = sector_banks(scene.banks)
    if (aspect.shadows and sectors == 0) or (aspect.skylight and SKYVIEW_BANK not in scene.banks):
        raise PlanError(
            "shadows and sky light need a scene with horizon banks: build it with "
            "station scene build --horizon (a sample scene gets them when asked)",
            alternatives=(Alternative.HORIZON_SCENE, Alternative.NO_SHADOWS),
        )
    if not aspect.shadows:
        return ShadowPlan(False, True)
    az, el = aspect.sun()
    lower, upper, w = bracket(az, sectors)
    tops = []
    for k in (lower, upper):
        coding = scene.codings.get(sector_bank(k))
        tops.append(coding.top if isinstance(coding, HorizonCoding) else 90.0)
    reason = ""
    if aspect.lighting().direct <= 0.0:
        reason = "no direct light"
    elif el - SUN_RADIUS_DEG >= max(tops):
        reason = (
            f"the sun ({el:.1f} deg) is above every horizon of sectors {lower} and {upper} "
            f"({max(tops):.1f} deg at most)"
        )
    banks = None if reason else _slots(lower, upper)
    return ShadowPlan(
        True, aspect.skylight, sectors, sector_of(az, sectors), (lower, upper), w, banks, reason
    )


def _slots(lower: int, upper: int) -> tuple[str, str]:
    """(path A, path B) banks of a bracket: the even-numbered sector on A, the odd on B, so
    the next bracket keeps one of them where it is (an odd sector count's wrap-around
    bracket has two even sectors: the lower then goes on B)."""
    if lower % 2 == 0 and upper % 2 == 1:
        return sector_bank(lower), sector_bank(upper)
    if upper % 2 == 0 and lower % 2 == 1:
        return sector_bank(upper), sector_bank(lower)
    return sector_bank(upper), sector_bank(lower)


def _weight_b(shadow: ShadowPlan) -> float:
    """The weight of the bank on the sunlit evaluation's path B."""
    if shadow.banks is None or shadow.bracket is None:
        return 0.5
    upper = sector_bank(shadow.bracket[1])
    return shadow.weight if shadow.banks[1] == upper else 1.0 - shadow.weight


def _mask_bank(prep: PreparedScene) -> str:
    """The one bank a constant albedo without shading or haze reads to find the sky."""
    if "depth" in prep.banks:
        return "depth"
    single = {OrientationKind.SINGLE: "orient", OrientationKind.LINEAR3: "nz"}.get(prep.kind)
    if single is None:  # a bank pair reserves its sky address in neither bank alone
        raise PlanError(
            "a constant albedo without shading needs one bank that marks the sky "
            "(a depth bank, or an orientation coding other than pair88)",
            alternatives=(
                Alternative.DEPTH_BANK,
                Alternative.CODING_SINGLE,
                Alternative.CODING_LINEAR3,
            ),
        )
    return single


# ------------------------------------------------------------------ per-evaluation LUTs


def _path(src: Input, node: NodeSpec, ctx: _Ctx) -> tuple[Ints, Input]:
    """(input code per tuple, the source whose reach it has) for one input of an evaluation."""
    t = ctx.tuples.codes
    if isinstance(src, BankInput):
        return t[src.bank], src
    if isinstance(src, PairInput):
        hi, lo = PAIR_BANKS
        return t[hi] * 256 + t[lo], src
    if isinstance(src, NodeInput):
        return ctx.codes[src.node], src
    # An unused path still reads a bank (the evaluation's first): its LUT must hold 0 there.
    first = BankInput(node.banks_read()[0])
    return t[first.bank], first


def _reach(codes: Ints, n: int) -> Bools:
    r = np.zeros(n, dtype=bool)
    r[codes] = True
    return r


def _reaches(key: Input, codes: Ints, n: int, ctx: _Ctx) -> tuple[Bools, Bools]:
    """(codes any pixel reaches, codes terrain reaches) of one input; bank ones cached."""
    hit = ctx.reach.get(key)
    if hit is not None:
        return hit
    cache = ctx.prep.reach_cache
    ckey = (tuple(sorted(ctx.tuples.codes)), key)
    banked = not isinstance(key, NodeInput)
    if banked and ckey in cache:
        hit = cache[ckey]
    else:
        hit = (_reach(codes, n), _reach(np.take(codes, ctx.terrain_idx), n))
        if banked:
            cache[ckey] = hit
    ctx.reach[key] = hit
    return hit


def _output_reach(name: str, code: U8, r: Ints, ctx: _Ctx) -> Bools:
    """Reachable output entries (``r``) of an evaluation; records which output codes its
    readers get."""
    n_out = ctx.dp.entries
    r_all = _reach(r, n_out)
    r_ter = _reach(np.take(r, ctx.terrain_idx), n_out)
    c_all, c_ter = np.zeros(256, bool), np.zeros(256, bool)
    c_all[code[r_all]] = True
    c_ter[code[r_ter]] = True
    ctx.reach[NodeInput(name)] = (c_all, c_ter)
    return r_all


def _kinds(src: Input, ctx: _Ctx, n: int) -> Kinds:
    k = np.zeros(n, dtype=np.int8)
    if isinstance(src, NodeInput):
        return ctx.tables[src.node][1]
    if isinstance(src, NoInput):
        return k
    k[ctx.prep.sky_code[src.bank if isinstance(src, BankInput) else "pair"]] = L.SKY
    return k


def _pad_bool(mask: Bools, n: int) -> Bools:
    out = np.zeros(n, dtype=bool)
    out[: len(mask)] = mask
    return out


def _pad(lut: I16, n: int) -> I16:
    out = np.zeros(n, dtype=np.int16)
    out[: len(lut)] = lut
    return out


def _shading(src: Input, ctx: _Ctx) -> Floats:
    """Shading ``clip(S.N, 0, 1)`` of every orientation code (bank or pair address)."""
    normals = ctx.prep.values["pair" if isinstance(src, PairInput) else "orient"]
    decoded: Floats = np.clip(normals @ ctx.sun, 0.0, 1.0)
    if ctx.prep.spread is not None:
        return ctx.prep.spread.minimax(ctx.sun, decoded)
    return decoded


def _build(node: NodeSpec, ctx: _Ctx, sched: Schedule) -> ProcessorConfig:
    if node.kind == NodeKind.TABLE:
        return _build_table(node, ctx, sched)
    dp = ctx.dp
    ca, wa = _path(node.a, node, ctx)
    cb, wb = _path(node.b, node, ctx)
    na = dp.pair_entries if isinstance(wa, PairInput) else dp.input_entries
    nb = dp.input_entries
    ka, kb = _kinds(wa, ctx, na), _kinds(node.b, ctx, nb)
    terrain = ctx.terrain
    (care_a, ra), (care_b, rb) = _reaches(wa, ca, na, ctx), _reaches(wb, cb, nb, ctx)
    vals = ctx.prep.values
    k = 1 if node.channel is None else node.channel
    s = ctx.sun
    layout: L.Layout
    post: Callable[[Ints], Floats]
    if node.kind in (NodeKind.SHADE, NodeKind.FINAL):
        if node.kind == NodeKind.SHADE:
            va, vb = np.clip(_shading(wa, ctx), 0.0, 1.0), np.zeros(nb)
        else:
            assert isinstance(node.a, NodeInput)
            va, vb = ctx.tables[node.a.node][0], s[2] * vals["nz"]
        # The direct-light scale goes into the input LUTs with the sun, so the output LUTs
        # of a constant albedo stay the same through sunset too (a twilight move: 0.5 KB).
        va, vb = ctx.direct * va, ctx.direct * vb
        lut_a, lut_b, lin = L.linear_luts(dp, va, ka, vb, kb, dp.shade_scale, dp.shade_offset)
        layout = lin

        def post(r: Ints) -> Floats:
            out: Floats = np.clip(lin.value(r), 0.0, 1.0)
            return out

        reach_x = np.clip(va[ra].max(initial=0.0) + vb[rb].max(initial=0.0), 0.0, 1.0)
        xmax = float(reach_x)
        colour = np.asarray(ctx.colour)
    elif node.kind == NodeKind.SUNLIT:
        # the horizon interpolated between two sectors' banks against the sun (luts)
        assert isinstance(node.a, BankInput) and isinstance(node.b, BankInput)
        ha, hb = vals[node.a.bank], vals[node.b.bank]
        lut_a, lut_b, sun = L.sunlit_luts(dp, ha, ka, hb, kb, ctx.sun_elevation, ctx.weight_b)
        layout = sun

        def post(r: Ints) -> Floats:
            return sun.value(r)

        xmax, colour = 1.0, np.asarray(ctx.colour)
    elif node.kind == NodeKind.SHADOW:
        # shading x the visible share of the sun's disc, on a fixed log scale (luts)
        if isinstance(wa, NodeInput):
            xa = np.clip(ctx.tables[wa.node][0], 0.0, 1.0)
        else:
            xa = ctx.direct * np.clip(_shading(wa, ctx), 0.0, 1.0)
        assert isinstance(node.b, NodeInput)
        xb = np.clip(ctx.tables[node.b.node][0], 0.0, 1.0)  # fixed codes: path B never changes
        lut_a, lut_b, log = L.fixed_log_luts(dp, xa, ka, xb, kb)
        layout = log
        ctx.sun_mask = _sun_mask(node.b.node, L.log_factor(dp, lut_b[:nb], log), ctx, sched)

        def post(r: Ints) -> Floats:
            out: Floats = np.clip(log.value(r), 0.0, 1.0)
            return out

        xmax, colour = 1.0, np.asarray(ctx.colour)
    elif node.kind == NodeKind.SKY:
        # (1 - s) x lit + s sky V: a sum, as equation (3) itself (linear LUTs)
        w_sun, w_sky = light_weights(True)
        if isinstance(wa, NodeInput):
            va = w_sun * np.clip(ctx.tables[wa.node][0], 0.0, 1.0)
        else:
            va = w_sun * ctx.direct * np.clip(_shading(wa, ctx), 0.0, 1.0)
        assert isinstance(node.b, BankInput)
        vb = w_sky * ctx.sky * np.clip(vals[node.b.bank], 0.0, 1.0)
        lut_a, lut_b, lin = L.linear_luts(dp, va, ka, vb, kb, dp.shade_scale, dp.shade_offset)
        layout = lin

        def post(r: Ints) -> Floats:
            out: Floats = np.clip(lin.value(r), 0.0, 1.0)
            return out

        xmax, colour = 1.0, np.asarray(ctx.colour)
    elif node.kind == NodeKind.PARTIAL:
        va, vb = s[0] * vals["nx"], s[1] * vals["ny"]
        t = va[ca] + vb[cb]
        tmax = float(np.abs(t[terrain]).max(initial=0.0))
        scale = dp.partial_scale / max(tmax, 1e-6)
        lut_a, lut_b, lin = L.linear_luts(dp, va, ka, vb, kb, scale)
        r = _alu(dp, lut_a, lut_b, ca, cb, lin.shift)
        code, dec, kinds = L.partial_quantizer(
            dp, r[terrain] + dp.lo, ctx.tuples.weight[terrain], t[terrain], sky=dp.partial_has_sky
        )
        out = np.broadcast_to(code, (3, code.size)).copy()
        ctx.tables[node.name] = (dec, kinds)
        ctx.codes[node.name] = np.take(code.astype(np.intp), r)
        care_out = _output_reach(node.name, code, r, ctx)
        return _config(
            node, sched, ctx, (lut_a, lut_b), AluOp.ADD, lin.shift, out, (care_a, care_b), care_out
        )
    elif node.kind == NodeKind.MULT:
        if isinstance(wa, NodeInput):
            xa, gain = ctx.tables[wa.node][0], 1.0
        else:
            xa, gain = np.maximum(_shading(wa, ctx), 0.0), ctx.direct
        assert isinstance(node.b, BankInput)
        xb = vals[node.b.bank]
        lut_a, lut_b, log = L.log_luts(dp, xa, ka, ra, xb, kb, rb)
        layout = log

        def post(r: Ints) -> Floats:
            out: Floats = gain * log.value(r)
            return out

        xmax = gain * log.xmax
        colour = np.ones(3)
    elif node.kind == NodeKind.HAZE:
        if isinstance(wa, NodeInput):
            x = ctx.tables[wa.node][0]
            i1 = x if ctx.kinds[wa.node] == NodeKind.MULT else ctx.colour[k] * x
        else:  # case 2: I' = R_k, the albedo coding's value of each code (no intermediate)
            assert isinstance(wa, BankInput)
            i1 = vals[wa.bank]
        h = ctx.horizon[k]
        lut_a, lut_b, haze = L.haze_luts(
            dp, i1 - h, ka, ra, vals["depth"], kb, rb, ctx.scattering[k]
        )
        layout = haze

        def post(r: Ints) -> Floats:
            out: Floats = h + haze.value(r)
            return out

        xmax, colour = 1.0, np.ones(3)
    else:  # pragma: no cover - the planner makes only these kinds
        raise AssertionError(node.kind)
    r = _alu(dp, lut_a, lut_b, ca, cb, layout.shift)
    base = post(dp.levels())
    if node.channels:  # displayed: radiance -> DN through the tone curve, sky reserved
        rad = colour[:, None] * base[None, :]
        if node.channel is not None:
            rad[:] = rad[node.channel]
        out = L.to_uint8(ctx.tone.apply(rad))
        sky = ctx.sky_dn if node.channel is None else np.full(3, ctx.sky_dn[node.channel])
        out[:, -1] = L.to_uint8(sky)
        care_out = _reach(r, dp.entries)
    else:  # an 8-bit intermediate for the next evaluation
        enc = L.IntermediateCode(max(xmax, 0.0), ctx.tone.gamma)
        code = enc.encode(base)
        code[-1] = enc.SKY_CODE
        out = np.broadcast_to(code, (3, code.size)).copy()
        ctx.tables[node.name] = enc.decode()
        ctx.codes[node.name] = np.take(code.astype(np.intp), r)
        care_out = _output_reach(node.name, code, r, ctx)
        if node.kind == NodeKind.SUNLIT:
            ctx.sunlit = (lut_a, lut_b, layout.shift, code)
    # A displayed linear shading has output LUTs that do not depend on the sun: send them
    # whole once, so a later sun move (reaching other output entries) needs no output LUT.
    # The shadow and sky evaluations have fixed layouts and intermediate codes (their values
    # stay in 0..1): their output LUTs too go whole once, so a sun move sends input LUTs.
    full = (node.kind in (NodeKind.SHADE, NodeKind.FINAL) and bool(node.channels)) or (
        node.kind in (NodeKind.SHADOW, NodeKind.SKY)
    )
    return _config(
        node,
        sched,
        ctx,
        (lut_a, lut_b),
        AluOp.ADD,
        layout.shift,
        out,
        (care_a, care_b),
        care_out,
        full,
    )


def _sun_mask(sunlit: str, factor: Floats, ctx: _Ctx, sched: Schedule) -> SunMask:
    """The device's visible share per pixel: the sunlit evaluation's LUTs and ALU, then the
    factor the shadow's path B takes for each of its codes."""
    assert ctx.sunlit is not None
    lut_a, lut_b, shift, code = ctx.sunlit
    pa, pb = sched.sources[sunlit]
    dp = ctx.dp
    return SunMask(
        (pa.index, pb.index),
        (lut_a, lut_b),
        shift,
        dp.alu_min,
        dp.alu_max,
        dp.drop,
        np.take(factor, code.astype(np.intp)),
    )


def _build_table(node: NodeSpec, ctx: _Ctx, sched: Schedule) -> ProcessorConfig:
    """Case 2 as a function of one bank's code, exact per code (see ``plan``).

    Path A sends each code to its own level (its code; the sky code to the highest), path B
    holds 0, and the output LUTs hold the displayed value of each code: the haze of a
    constant albedo at the code's depth, an albedo code's value, or the constant albedo.
    """
    dp = ctx.dp
    assert isinstance(node.a, BankInput)
    bank = node.a.bank
    codes = ctx.tuples.codes[bank]
    ka = _kinds(node.a, ctx, dp.input_entries)
    care, _ = _reaches(node.a, codes, dp.input_entries, ctx)
    lut_a, lut_b, shift = L.table_luts(dp, ka)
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
    r = _alu(dp, lut_a, lut_b, codes, codes, shift)
    out = np.zeros((3, dp.entries), dtype=np.uint8)
    out[:, L.table_index(dp, np.arange(rad.shape[1]))] = L.to_uint8(ctx.tone.apply(rad))
    sky = ctx.sky_dn if node.channel is None else np.full(3, ctx.sky_dn[node.channel])
    out[:, -1] = L.to_uint8(sky)
    return _config(
        node, sched, ctx, (lut_a, lut_b), AluOp.ADD, shift, out, (care, care), _reach(r, dp.entries)
    )


def _alu(dp: L.Datapath, lut_a: I16, lut_b: I16, ca: Ints, cb: Ints, shift: int) -> Ints:
    """The datapath of SPEC section 1 on code tuples: the output LUT entry of
    ``sat((A[a] + B[b]) >> shift)``."""
    s = np.take(lut_a.astype(np.int32), ca)
    s += np.take(lut_b.astype(np.int32), cb)
    out: Ints = dp.index(s, shift).astype(np.intp)
    return out


def _config(
    node: NodeSpec,
    sched: Schedule,
    ctx: _Ctx,
    lut: tuple[I16, I16],
    op: AluOp,
    shift: int,
    out: U8,
    care: tuple[Bools, Bools],
    care_out: Bools,
    full_out: bool = False,
) -> ProcessorConfig:
    n = ctx.dp.input_size
    paths = sched.sources[node.name]
    care_in = (_pad_bool(care[0], n), _pad_bool(care[1], n))
    if full_out:
        care_out = np.ones_like(care_out)
    # Only what is read matters: all three channels of the live display, else the one
    # channel a pass writes back or the next processor reads (PREVIOUS channel 0).
    live = sched.live is not None and sched.live.node == node.name
    route, channel, bank = Route.DISPLAY, 0, 0
    if node.name in sched.writes:
        route, bank = Route.WRITEBACK, sched.writes[node.name]
        channel = (
            0
            if (
                not node.channels
                or sched.display_banks is not None
                and len(set(sched.display_banks)) == 1
            )
            else node.channels[0]
        )
    return ProcessorConfig(
        paths=paths,
        luts_in=(_pad(lut[0], n), _pad(lut[1], n)),
        care_in=care_in,
        op=op,
        shift=shift,
        luts_out=np.ascontiguousarray(out),
        care_out=care_out,
        route=route,
        channel=channel,
        bank=bank,
        label=node.name,
        out_channels=(0, 1, 2) if live else (channel,),
    )


# ------------------------------------------------------------------ the program

#: The coding a plan names when the bundle's manifest does not (a bundle built by hand).
_UNNAMED_CODING = {
    OrientationKind.SINGLE: "single-bank",
    OrientationKind.PAIR: "pair88",
    OrientationKind.LINEAR3: "linear3",
}


def _assemble(
    scene: SceneBundle,
    nodes: list[NodeSpec],
    sched: Schedule,
    configs: dict[str, ProcessorConfig],
    prep: PreparedScene,
    aspect: Aspect,
    photo: bool,
    hazy: bool,
    shadow: ShadowPlan | None = None,
) -> DeviceProgram:
    by_name = {n.name: n for n in nodes}
    coding_name = str(scene.meta.get("orientation") or _UNNAMED_CODING[prep.kind])
    steps: list[Step] = []
    for s in sched.steps:
        procs = {p: configs[name] for p, name in s.procs.items()}
        passes = []
        for pp in s.passes:
            name = s.procs[pp.processor]
            cascade = cascaded_from(by_name[name], sched.cascade_edges) is not None
            units = [s.procs[pp.processor - 1], name] if cascade else [name]
            reads: set[int] = set()
            for u in units:
                for path in sched.sources[u]:
                    if path.source == Source.BANK:
                        reads.add(path.index)
                    elif path.source == Source.BANK_PAIR:
                        reads |= {path.index, path.index2}
            passes.append(
                PassSpec(pp.processor, pp.bank, tuple(sorted(reads)), cascade, label=name)
            )
        steps.append(Step(procs, passes))
    if sched.live is not None:
        display = DisplayConfig(DisplayMode.LIVE, sched.live.processor)
    else:
        assert sched.display_banks is not None
        display = DisplayConfig(DisplayMode.BANKS, 0, sched.display_banks)
    steps[-1].display = display
    banks = {sched.scene_index[b]: prep.banks[b] for b in sched.scene_banks}
    digest = {sched.scene_index[b]: prep.digest[b] for b in sched.scene_banks}
    plan = Plan(
        coding=coding_name,
        method=sched.method,
        evaluations=tuple(n.name for n in nodes),
        passes=tuple(p.label for s in steps for p in s.passes),
        steps=len(steps),
        cascade=tuple(sorted(f"{a}->{b}" for a, b in sched.cascade_edges)),
        scene_banks=dict(sched.scene_index),
        work_banks=dict(sched.work_index),
        display=display,
        banks_used=sched.banks_used,
        atomic=sched.atomic,
        display_sets=sched.display_sets,
        albedo="photo" if photo else "constant",
        haze=hazy,
        monochrome=aspect.monochrome,
        shading=aspect.shading,
        frame=(prep.frame[1], prep.frame[0]),
        visibility_km=aspect.visibility_km,
        per_channel=any(n.channel is not None for n in nodes),
        aliased=tuple(sched.aliased),
        not_atomic=sched.not_atomic,
        merged=tuple((b, n) for b, n in prep.merged.items() if b in sched.scene_banks),
        shadow=shadow,
    )
    return DeviceProgram(
        frame=prep.frame,
        region=(prep.height, prep.width),
        banks=banks,
        bank_digest=digest,
        steps=steps,
        display=display,
        plan=plan,
        display_sets=sched.display_sets,
    )
