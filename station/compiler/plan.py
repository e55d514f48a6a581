"""The planner: which evaluations an aspect needs, on which processors, in which banks.

An aspect becomes a small graph of *evaluations* (one processor, two input paths):

- ``shade``  (paper44, palette, pair88): orientation code -> ``S.N`` (equation 3);
- ``partial`` -> ``final`` (linear3): ``Sx nx + Sy ny`` on one processor, an 8-bit code of
  it read by the next, which adds ``Sz nz``;
- ``mult``: albedo x shading as ``exp(log a + log b)`` (Figure 5);
- ``sunlit`` -> ``shadow``: the share of the sun's disc above the horizon interpolated
  between the two sector centres either side of the sun (two horizon banks, a sum on a fixed
  scale), then shading x that share in the log domain on a fixed scale, so a sun move
  changes only a few LUT entries;
- ``sky``: ``(1 - s) x`` (shading, or the shadowed shading) ``+ s sky V`` (the sky-view
  bank), a sum like equation (3) itself;
- ``haze``: equation (4) from an 8-bit ``I'`` and the depth bank (Figure 6), or, without
  shading (the paper's case 2, visibility alone), from the albedo bank itself (``I' = R``);
- ``table``: a function of one bank's code, evaluated exactly per code into the output LUTs
  (case 2 only): the haze of a *constant* albedo is a function of the depth alone (one
  evaluation for all three channels, no albedo bank), and without haze the picture is the
  albedo through the tone curve (a constant albedo reads one bank only to find the sky).

An edge between two evaluations is a *cascade* (the consumer on processor p reads processor
p-1's output through PREVIOUS: no bank, no pass) or a *write-back* (the producer's pass
writes its output into a work bank that the consumer reads).  The two give identical bytes:
the intermediate 8-bit value and every LUT are the same either way.

Banks are a budget: scene banks (only those the aspect reads: no albedo bank for a constant
albedo, no depth bank without haze), work banks and display banks must fit the profile; if
they do not, :class:`~station.errors.PlanError` lists what would (``alternatives``).
"""

from __future__ import annotations

import enum
from dataclasses import dataclass, field

from protocol.commands import Source
from station.compiler.program import Alternative, NotAtomic, PathConfig
from station.errors import PlanError
from station.scene.codings import OrientationKind

__all__ = [
    "NodeKind",
    "BankInput",
    "PairInput",
    "NodeInput",
    "NoInput",
    "Input",
    "NodeSpec",
    "PassPlan",
    "LiveNode",
    "StepPlan",
    "Schedule",
    "Alternative",
    "make_graph",
    "cascaded_from",
    "schedule",
    "plan_or_explain",
]

CHANNEL_NAMES = "rgb"
#: The albedo bank of each channel (None: grey, the green channel's).
ALBEDO_BANK = {None: "albedo_g", 0: "albedo_r", 1: "albedo_g", 2: "albedo_b"}
PAIR_BANKS = ("n_hi", "n_lo")


class NodeKind(enum.Enum):
    """What an evaluation computes (see the module docstring)."""

    SHADE = "shade"
    PARTIAL = "partial"
    FINAL = "final"
    MULT = "mult"
    HAZE = "haze"
    TABLE = "table"
    SUNLIT = "sunlit"
    SHADOW = "shadow"
    SKY = "sky"


@dataclass(frozen=True)
class BankInput:
    """An input path reading one scene bank."""

    bank: str


@dataclass(frozen=True)
class PairInput:
    """An input path reading the orientation bank pair (``n_hi``, ``n_lo``) as 16 bits."""


@dataclass(frozen=True)
class NodeInput:
    """An input path reading another evaluation's 8-bit output."""

    node: str


@dataclass(frozen=True)
class NoInput:
    """An unused input path (it reads the evaluation's first bank through a zero LUT)."""


Input = BankInput | PairInput | NodeInput | NoInput


@dataclass(frozen=True)
class NodeSpec:
    """One evaluation of the graph (see the module docstring)."""

    name: str
    kind: NodeKind
    a: Input
    b: Input
    channels: tuple[int, ...] = ()  # displayed channels it computes (empty: intermediate)
    channel: int | None = None  # colour channel whose parameters it uses (None: all / grey)

    @property
    def inputs(self) -> tuple[Input, Input]:
        return (self.a, self.b)

    def node_input(self) -> str | None:
        """The first evaluation this one reads (None: it reads banks only)."""
        nodes = self.node_inputs()
        return nodes[0] if nodes else None

    def node_inputs(self) -> list[str]:
        """Every evaluation this one reads, path A first."""
        return [src.node for src in self.inputs if isinstance(src, NodeInput)]

    def banks_read(self) -> list[str]:
        out: list[str] = []
        for src in self.inputs:
            if isinstance(src, BankInput):
                out.append(src.bank)
            elif isinstance(src, PairInput):
                out += PAIR_BANKS
        return out


def make_graph(
    kind: OrientationKind,
    photo: bool,
    hazy: bool,
    mono: bool,
    shading: bool = True,
    mask_bank: str = "depth",
    horizon: tuple[str, str] | None = None,
    skyview: bool = False,
) -> list[NodeSpec]:
    """The evaluations of an aspect, in dependency order.

    ``shading`` False is case 2 (no orientation bank); ``mask_bank`` is then the bank a
    constant albedo without haze reads to tell terrain from sky. ``horizon``: the two
    horizon banks of the sectors either side of the sun (cast shadows; the even-numbered
    sector's on path A, so the banks keep their device banks from one bracket to the next);
    ``skyview``: sky light.
    """
    groups: list[tuple[tuple[int, ...], int | None]] = (
        [((0, 1, 2), None)] if mono else [((k,), k) for k in range(3)]
    )
    if not shading:
        return _visibility_graph(photo, hazy, groups, mask_bank)
    nodes: list[NodeSpec] = []
    orient: Input = PairInput() if kind == OrientationKind.PAIR else BankInput("orient")
    front: Input | None = None  # shading source for mult/haze
    lit_last = not photo and not hazy  # the lit term is the picture
    extra = horizon is not None or skyview
    if horizon is not None:
        nodes.append(
            NodeSpec("sunlit", NodeKind.SUNLIT, BankInput(horizon[0]), BankInput(horizon[1]))
        )
    if kind == OrientationKind.LINEAR3:
        nodes.append(NodeSpec("partial", NodeKind.PARTIAL, BankInput("nx"), BankInput("ny")))
        final_last = lit_last and not extra
        nodes.append(
            NodeSpec(
                "final",
                NodeKind.FINAL,
                NodeInput("partial"),
                BankInput("nz"),
                channels=(0, 1, 2) if final_last else (),
            )
        )
        front = NodeInput("final")
    if horizon is not None:
        nodes.append(
            NodeSpec(
                "shadow",
                NodeKind.SHADOW,
                front or orient,
                NodeInput("sunlit"),
                channels=(0, 1, 2) if lit_last and not skyview else (),
            )
        )
        front = NodeInput("shadow")
    if skyview:
        nodes.append(
            NodeSpec(
                "sky",
                NodeKind.SKY,
                front or orient,
                BankInput("skyview"),
                channels=(0, 1, 2) if lit_last else (),
            )
        )
        front = NodeInput("sky")
    if front is None and not photo:
        nodes.append(
            NodeSpec(
                "shade", NodeKind.SHADE, orient, NoInput(), channels=(0, 1, 2) if not hazy else ()
            )
        )
        front = NodeInput("shade")
    for chans, k in groups:  # one channel's chain after the other: work banks free early
        if photo:
            src = front if front is not None else orient
            nodes.append(
                NodeSpec(
                    f"mult_{_tag(k)}",
                    NodeKind.MULT,
                    src,
                    BankInput(ALBEDO_BANK[k]),
                    channels=() if hazy else chans,
                    channel=k,
                )
            )
        if hazy:
            hsrc = NodeInput(f"mult_{_tag(k)}") if photo else front
            assert hsrc is not None
            nodes.append(
                NodeSpec(
                    f"haze_{_tag(k)}",
                    NodeKind.HAZE,
                    hsrc,
                    BankInput("depth"),
                    channels=chans,
                    channel=k,
                )
            )
    return nodes


def _visibility_graph(
    photo: bool, hazy: bool, groups: list[tuple[tuple[int, ...], int | None]], mask_bank: str
) -> list[NodeSpec]:
    """Case 2: ``I' = R_k``, hazed (equation 4) or shown as it is."""
    if not photo:  # a function of one bank's code, all three channels at once
        bank = "depth" if hazy else mask_bank
        name = "haze_table" if hazy else "albedo_table"
        return [NodeSpec(name, NodeKind.TABLE, BankInput(bank), NoInput(), channels=(0, 1, 2))]
    nodes = []
    for chans, k in groups:
        if hazy:
            nodes.append(
                NodeSpec(
                    f"haze_{_tag(k)}",
                    NodeKind.HAZE,
                    BankInput(ALBEDO_BANK[k]),
                    BankInput("depth"),
                    channels=chans,
                    channel=k,
                )
            )
        else:
            nodes.append(
                NodeSpec(
                    f"albedo_{_tag(k)}",
                    NodeKind.TABLE,
                    BankInput(ALBEDO_BANK[k]),
                    NoInput(),
                    channels=chans,
                    channel=k,
                )
            )
    return nodes


def _tag(k: int | None) -> str:
    return "grey" if k is None else CHANNEL_NAMES[k]


@dataclass(frozen=True)
class PassPlan:
    """A pass of processor ``processor`` writing output ``channel`` into ``bank``."""

    processor: int
    bank: int
    channel: int


@dataclass(frozen=True)
class LiveNode:
    """The evaluation the display shows LIVE, and its processor."""

    processor: int
    node: str


@dataclass
class StepPlan:
    """Processors (-> evaluation) configured together, and the passes run after the commit."""

    procs: dict[int, str]
    passes: list[PassPlan] = field(default_factory=list)


@dataclass
class Schedule:
    """Processor assignment, passes and banks of a graph."""

    method: str
    steps: list[StepPlan]
    live: LiveNode | None
    display_banks: tuple[int, int, int] | None
    scene_index: dict[str, int]  #: scene bank name -> device bank
    work_index: dict[str, int]  #: evaluation -> device (work) bank holding its output
    sources: dict[str, tuple[PathConfig, PathConfig]]  #: what each evaluation's paths read
    cascade_edges: set[tuple[str, str]] = field(default_factory=set)  #: (producer, consumer)
    scene_banks: list[str] = field(default_factory=list)
    banks_used: int = 0
    writes: dict[str, int] = field(default_factory=dict)  # node -> bank its pass writes
    aliased: list[str] = field(default_factory=list)  # work values kept in a display bank
    #: two display sets (front/back, swapped by the controller) when the budget allows
    display_sets: tuple[tuple[int, int, int], tuple[int, int, int]] | None = None
    atomic: bool = True  #: every update shows the old picture, then the new one, nothing between
    not_atomic: NotAtomic | None = None  #: why not (and what would make it atomic)
    double_needs: int = 0  #: banks two display sets would need

    @property
    def work_banks(self) -> list[str]:
        """Evaluations whose output goes through a work bank."""
        return list(self.work_index)


class _OverBudget(Exception):
    def __init__(self, needed: int, detail: str) -> None:
        super().__init__(detail)
        self.needed = needed


def schedule(nodes: list[NodeSpec], method: str, processors: int, banks: int) -> Schedule:
    """Place the graph on the processors and banks (raises ``_OverBudget``)."""
    by_name = {n.name: n for n in nodes}
    consumers: dict[str, list[str]] = {n.name: [] for n in nodes}
    for n in nodes:
        for src in n.node_inputs():
            consumers[src].append(n.name)
    cascade = _cascade_edges(nodes, method, processors)
    finals = [n for n in nodes if n.channels]
    mono_final = len(finals) == 1 and finals[0].channels == (0, 1, 2)
    live_node: str | None = None
    if mono_final:
        f = finals[0]
        grey = f.kind in (NodeKind.HAZE, NodeKind.MULT) and f.channel is None
        # multipass shows a grey haze through a display bank, so a haze change is one pass
        if len(nodes) == 1 or method == "cascade" or not grey:
            live_node = f.name
    units = _units(nodes, consumers, cascade, live_node)
    steps, unit_step = _pack(units, processors)
    scene_banks: list[str] = []
    for n in nodes:
        for b in n.banks_read():
            if b not in scene_banks:
                scene_banks.append(b)
    # The horizon banks in the profile's top banks (path A's the last): the other banks keep
    # their device banks whether or not a horizon bank is needed, and each horizon slot
    # keeps its parity from one bracket to the next.
    horizon = [b for n in nodes if n.kind == NodeKind.SUNLIT for b in n.banks_read()]
    scene_banks = [b for b in scene_banks if b not in horizon]
    order = [u[-1] for u in units if u[-1] != live_node]
    n_display = 0 if live_node is not None else (1 if mono_final else 3)
    double_needs = 0

    def allocate(displays: int, allow_alias: bool = True) -> _Allocation:
        return _allocate(
            order,
            by_name,
            consumers,
            cascade,
            live_node,
            scene_banks,
            displays,
            mono_final,
            banks,
            allow_alias,
            horizon,
        )

    try:  # several passes write displayed banks: give them a second set to write into
        if n_display != 3:
            raise _OverBudget(0, "one display bank at most")
        index, work, display, writes, aliased = allocate(6, allow_alias=False)
    except _OverBudget as exc:
        double_needs = exc.needed
        index, work, display, writes, aliased = allocate(n_display)
    scene_banks += horizon
    sources = {n.name: _sources(n, index, writes, cascade) for n in nodes}
    for u, (si, where) in zip(units, unit_step, strict=True):
        name = u[-1]
        if name == live_node:
            continue
        proc = next(p for p, nm in where.items() if nm == name)
        node = by_name[name]
        channel = 0 if (not node.channels or mono_final) else node.channels[0]
        steps[si].passes.append(PassPlan(proc, writes[name], channel))
    live = None
    if live_node is not None:
        where = unit_step[-1][1]
        live = LiveNode(next(p for p, nm in where.items() if nm == live_node), live_node)
    disp = None
    if live is None:
        disp = (display[0],) * 3 if mono_final else (display[0], display[1], display[2])
    used = sorted(set(index.values()) | set(work.values()) | set(display))
    sets = None
    if len(display) == 6:
        sets = ((display[0], display[1], display[2]), (display[3], display[4], display[5]))
    # LIVE: atomic if its one commit makes the whole picture (no pass writes a bank it reads)
    atomic = (
        sets is not None
        or (live is None and mono_final)
        or (live is not None and not any(st.passes for st in steps))
    )
    return Schedule(
        method,
        steps,
        live,
        disp,
        index,
        work,
        sources,
        cascade,
        scene_banks,
        len(used),
        writes,
        aliased,
        sets,
        atomic,
        None,
        double_needs,
    )


def _cascade_edges(nodes: list[NodeSpec], method: str, processors: int) -> set[tuple[str, str]]:
    """Edges evaluated by PREVIOUS: the producer (on p-1) must itself read only banks; an
    evaluation reading two others cascades the first that does, the other by write-back."""
    level: dict[str, int] = {}
    cascade: set[tuple[str, str]] = set()
    for n in nodes:
        srcs = [s for s in n.node_inputs() if level[s] == 0]
        if srcs and method == "cascade" and processors >= 2:
            cascade.add((srcs[0], n.name))
            level[n.name] = 1
        else:
            level[n.name] = 0
    return cascade


def _units(
    nodes: list[NodeSpec],
    consumers: dict[str, list[str]],
    cascade: set[tuple[str, str]],
    live_node: str | None,
) -> list[tuple[str, ...]]:
    """Evaluations that run as passes (or live), each with its cascaded producer."""
    linked = {n.name for n in nodes if any((n.name, c) not in cascade for c in consumers[n.name])}
    units = [
        _unit(n, cascade) for n in nodes if n.name in linked or (n.channels and n.name != live_node)
    ]
    if live_node is not None:
        units.append(_unit(next(n for n in nodes if n.name == live_node), cascade))
    return units


def _pack(
    units: list[tuple[str, ...]], processors: int
) -> tuple[list[StepPlan], list[tuple[int, dict[int, str]]]]:
    """Greedy packing of units onto processors, a new step (commit) when they run out."""
    steps: list[StepPlan] = []
    procs: dict[int, str] = {}
    unit_step: list[tuple[int, dict[int, str]]] = []
    for unit in units:
        want = _placement(unit, procs, processors)
        if want is None:
            steps.append(StepPlan(procs))
            procs = {}
            want = _placement(unit, procs, processors)
            if want is None:
                raise PlanError(f"evaluation {unit} needs more processors than {processors}")
        procs.update(want)
        unit_step.append((len(steps), want))
    steps.append(StepPlan(procs))
    return steps, unit_step


#: What :func:`_allocate` gives: device bank of every scene bank, of every work value, the
#: display banks, the bank each evaluation writes, the work values living in a display bank.
_Allocation = tuple[dict[str, int], dict[str, int], list[int], dict[str, int], list[str]]


def _allocate(
    order: list[str],
    by_name: dict[str, NodeSpec],
    consumers: dict[str, list[str]],
    cascade: set[tuple[str, str]],
    live_node: str | None,
    scene_banks: list[str],
    n_display: int,
    mono_final: bool,
    banks: int,
    allow_alias: bool = True,
    top: list[str] | None = None,
) -> _Allocation:
    """Scene banks, then display banks, then work banks (shared only when over budget);
    the scene banks ``top`` in the last banks of the profile (the first in the last).

    ``n_display`` 6 is two display sets (double buffering): no work value may then live in a
    display bank (``allow_alias`` False), since the front set is on the screen.
    """
    work_nodes = [n for n in order if not by_name[n].channels]
    last_use = _last_use(order, by_name, cascade, live_node)
    top = top or []
    base = len(scene_banks) + n_display
    room = banks - len(top)  # device banks below the top ones
    reuse = base + len(work_nodes) > room  # then free a work bank after its last reader
    # ... and let a work value read only by one display pass live in that display bank.
    alias = {
        w: consumers[w][0]
        for w in work_nodes
        if reuse
        and allow_alias
        and len(consumers[w]) == 1
        and consumers[w][0] in order
        and by_name[consumers[w][0]].channels
        and not mono_final
    }
    peak = _work_peak([o for o in order if o not in alias], by_name, last_use, reuse)
    if base + peak > room:
        named = [*scene_banks, *top]
        raise _OverBudget(
            base + peak + len(top),
            f"{len(named)} scene banks ({', '.join(named)}), "
            f"{peak} work and {n_display} display banks",
        )
    index: dict[str, int] = {b: i for i, b in enumerate(scene_banks)}
    index.update({b: banks - 1 - i for i, b in enumerate(top)})
    work: dict[str, int] = {}
    display = list(range(len(scene_banks), base))
    free_work = list(range(base, room))
    writes: dict[str, int] = {}
    held: dict[str, int] = {}
    for i, name in enumerate(order):
        if reuse:
            for w, b in list(held.items()):
                if last_use.get(w, -1) <= i:  # a pass may write the bank it reads
                    free_work.insert(0, b)
                    del held[w]
        node = by_name[name]
        if node.channels:
            writes[name] = display[0 if mono_final else node.channels[0]]
        elif name in alias:
            writes[name] = display[by_name[alias[name]].channels[0]]
            work[name] = writes[name]
        else:
            writes[name] = free_work.pop(0)
            held[name] = writes[name]
            work[name] = writes[name]
    return index, work, display, writes, sorted(alias)


def _sources(
    n: NodeSpec, index: dict[str, int], writes: dict[str, int], cascade: set[tuple[str, str]]
) -> tuple[PathConfig, PathConfig]:
    """What each input path of an evaluation reads on the device."""
    pair: list[PathConfig] = []
    for src in n.inputs:
        if isinstance(src, BankInput):
            pair.append(PathConfig(Source.BANK, index[src.bank]))
        elif isinstance(src, PairInput):
            pair.append(PathConfig(Source.BANK_PAIR, index[PAIR_BANKS[0]], index[PAIR_BANKS[1]]))
        elif isinstance(src, NodeInput):
            if (src.node, n.name) in cascade:
                pair.append(PathConfig(Source.PREVIOUS, 0))
            else:
                pair.append(PathConfig(Source.BANK, writes[src.node]))
        else:  # an unused path reads the evaluation's first bank through a zero LUT
            first = n.banks_read()
            pair.append(PathConfig(Source.BANK, index[first[0]] if first else 0))
    return pair[0], pair[1]


def cascaded_from(n: NodeSpec, cascade: set[tuple[str, str]]) -> str | None:
    """The evaluation ``n`` reads through PREVIOUS (None: none)."""
    return next((s for s in n.node_inputs() if (s, n.name) in cascade), None)


def _unit(n: NodeSpec, cascade: set[tuple[str, str]]) -> tuple[str, ...]:
    src = cascaded_from(n, cascade)
    return (n.name,) if src is None else (src, n.name)


def _placement(
    unit: tuple[str, ...], procs: dict[int, str], processors: int
) -> dict[int, str] | None:
    if len(unit) == 2:
        for p in range(1, processors):
            if procs.get(p - 1, unit[0]) == unit[0] and p not in procs:
                return {p - 1: unit[0], p: unit[1]}
        return None
    for p in range(processors):
        if p not in procs:
            return {p: unit[0]}
    return None


def _last_use(
    order: list[str],
    by_name: dict[str, NodeSpec],
    cascade: set[tuple[str, str]],
    live_node: str | None,
) -> dict[str, int]:
    """Index (in pass order) of the last pass reading each work bank (live: never freed)."""
    last: dict[str, int] = {}
    for i, name in enumerate([*order, *([live_node] if live_node else [])]):
        for u in _unit(by_name[name], cascade):
            for src in by_name[u].node_inputs():
                if (src, u) not in cascade:
                    last[src] = i if name != live_node else len(order) + 1
    return last


def _work_peak(
    order: list[str], by_name: dict[str, NodeSpec], last_use: dict[str, int], reuse: bool
) -> int:
    held: set[str] = set()
    peak = 0
    for i, name in enumerate(order):
        if reuse:
            held = {w for w in held if last_use.get(w, -1) > i}
        if not by_name[name].channels:
            held.add(name)
        peak = max(peak, len(held))
    return peak


def plan_or_explain(
    kind: OrientationKind,
    photo: bool,
    hazy: bool,
    mono: bool,
    method: str,
    processors: int,
    banks: int,
    profile_name: str,
    shading: bool = True,
    mask_bank: str = "depth",
    horizon: tuple[str, str] | None = None,
    skyview: bool = False,
) -> tuple[list[NodeSpec], Schedule]:
    """Graph and schedule for the request, or PlanError saying what would fit."""
    methods = ["cascade", "multipass"] if method == "auto" else [method]
    nodes = make_graph(kind, photo, hazy, mono, shading, mask_bank, horizon, skyview)
    # no orientation bank (None): the other codings are no alternative
    base = kind if shading else None
    needed = None
    for m in methods:
        try:
            sched = schedule(nodes, m, processors, banks)
        except _OverBudget as exc:
            if needed is None or exc.needed < needed.needed:
                needed = exc
            continue
        if not sched.atomic and sched.not_atomic is None:
            sched.not_atomic = _not_atomic(
                sched,
                base,
                photo,
                hazy,
                methods,
                processors,
                banks,
                shadow=horizon,
                sky=skyview,
            )
        return nodes, sched
    assert needed is not None
    fits: list[Alternative] = []
    for alt_kind in (OrientationKind.SINGLE, OrientationKind.PAIR, OrientationKind.LINEAR3):
        if (
            base is not None
            and alt_kind != base
            and _fits(
                alt_kind,
                photo,
                hazy,
                mono,
                methods,
                processors,
                banks,
                shadow=horizon,
                sky=skyview,
            )
        ):
            fits.append(_CODING[alt_kind])
    if not mono and _fits(
        base, photo, hazy, True, methods, processors, banks, shadow=horizon, sky=skyview
    ):
        fits.append(Alternative.MONOCHROME)
    if method != "auto" and _fits(
        base,
        photo,
        hazy,
        mono,
        ["cascade", "multipass"],
        processors,
        banks,
        shadow=horizon,
        sky=skyview,
    ):
        fits.append(Alternative.METHOD_AUTO)
    if (horizon or skyview) and _fits(base, photo, hazy, mono, methods, processors, banks):
        fits.append(Alternative.NO_SHADOWS)
    if _fits(base, photo, hazy, mono, methods, processors, 16, shadow=horizon, sky=skyview):
        fits.append(Alternative.EXTENDED_PROFILE)
    what = (
        f"{'colour' if not mono else 'monochrome'} {'photo' if photo else 'constant'} "
        f"albedo{' + haze' if hazy else ''}{' + shadows' if horizon else ''}"
        f"{' + sky light' if skyview else ''} "
        + (f"with {kind.value} orientation" if shading else "without shading")
        + f" ({', '.join(methods)})"
    )
    words = ", ".join(_FITS_WORDS[a] for a in fits) or "nothing smaller"
    raise PlanError(
        f"{what} needs {needed.needed} banks, profile {profile_name} has {banks}: "
        f"{needed}; would fit: {words}",
        alternatives=fits,
        banks_needed=needed.needed,
        banks_available=banks,
    )


_METHOD = {"cascade": Alternative.METHOD_CASCADE, "multipass": Alternative.METHOD_MULTIPASS}
_CODING = {
    OrientationKind.SINGLE: Alternative.CODING_SINGLE,
    OrientationKind.PAIR: Alternative.CODING_PAIR,
    OrientationKind.LINEAR3: Alternative.CODING_LINEAR3,
}
#: How an over-budget PlanError words each alternative (bank counts are its subject).
_FITS_WORDS = {
    Alternative.CODING_SINGLE: "coding paper44 or palette (one orientation bank)",
    Alternative.CODING_PAIR: "coding pair88 (two banks, extended profile only)",
    Alternative.CODING_LINEAR3: "coding linear3",
    Alternative.MONOCHROME: "monochrome",
    Alternative.METHOD_AUTO: "method auto",
    Alternative.EXTENDED_PROFILE: "the extended profile (16 banks)",
    Alternative.NO_SHADOWS: "no shadows or sky light",
}


def _not_atomic(
    sched: Schedule,
    base: OrientationKind | None,
    photo: bool,
    hazy: bool,
    methods: list[str],
    processors: int,
    banks: int,
    shadow: tuple[str, str] | None = None,
    sky: bool = False,
) -> NotAtomic:
    """Why a plan is not atomic (shows a mixed frame while an update runs), and what would
    make it atomic (``base`` None: no shading)."""
    alts: list[Alternative] = []
    if sched.live is not None:
        p = sched.live.processor
        shown = {p, p - 1} if any(b == sched.live.node for _, b in sched.cascade_edges) else {p}
        touched = any(shown & set(st.procs) for st in sched.steps[:-1])
        alts += [
            _METHOD[m]
            for m in ("cascade", "multipass")
            if m not in methods
            and _fits(
                base, photo, hazy, True, [m], processors, banks, atomic=True, shadow=shadow, sky=sky
            )
        ]
        if len(sched.steps) > 1:
            alts.append(Alternative.MORE_PROCESSORS)
        return NotAtomic(
            live=True,
            reconfigured=touched,
            steps=len(sched.steps),
            double_needs=sched.double_needs,
            banks=banks,
            alternatives=tuple(alts),
        )
    alts.append(Alternative.MONOCHROME)
    for other in ("cascade", "multipass"):
        if other not in methods and _fits(
            base,
            photo,
            hazy,
            False,
            [other],
            processors,
            banks,
            atomic=True,
            shadow=shadow,
            sky=sky,
        ):
            alts.append(_METHOD[other])
    for alt_kind in (OrientationKind.SINGLE, OrientationKind.LINEAR3, OrientationKind.PAIR):
        if (
            base is not None
            and alt_kind != base
            and (alt_kind != OrientationKind.PAIR or banks >= 16)
            and _fits(
                alt_kind,
                photo,
                hazy,
                False,
                methods,
                processors,
                banks,
                atomic=True,
                shadow=shadow,
                sky=sky,
            )
        ):
            alts.append(_CODING[alt_kind])
    if base is not None and _fits(
        None, photo, hazy, False, methods, processors, banks, atomic=True
    ):
        alts.append(Alternative.NO_SHADING)
    if banks < 16 and _fits(
        base, photo, hazy, False, methods, processors, 16, atomic=True, shadow=shadow, sky=sky
    ):
        alts.append(Alternative.EXTENDED_PROFILE)
    return NotAtomic(
        live=False,
        reconfigured=False,
        steps=len(sched.steps),
        double_needs=sched.double_needs,
        banks=banks,
        alternatives=tuple(alts),
    )


def _fits(
    kind: OrientationKind | None,
    photo: bool,
    hazy: bool,
    mono: bool,
    methods: list[str],
    processors: int,
    banks: int,
    atomic: bool = False,
    shadow: tuple[str, str] | None = None,
    sky: bool = False,
) -> bool:
    """Whether the request (``kind`` None: without shading) fits ``banks`` (and is atomic)."""
    lit = kind is not None
    nodes = make_graph(
        kind or OrientationKind.SINGLE,
        photo,
        hazy,
        mono,
        lit,
        horizon=shadow if lit else None,
        skyview=sky and lit,
    )
    for m in methods:
        try:
            s = schedule(nodes, m, processors, banks)
        except (_OverBudget, PlanError):
            continue
        if s.atomic or not atomic:
            return True
    return False
