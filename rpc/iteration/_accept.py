"""Acceptance of a drive on more than its rms error (``rpc iterate --accept``, issue 27).

A lab accepts a durability drive when its responses match the target in rms *and* do the
target's damage: :class:`AcceptCriteria` holds the criteria of a run, :func:`parse_accept` reads
them from the text of ``--accept``, :meth:`AcceptCriteria.evaluate` says for one drive whether
each holds (from the record's metrics, :func:`rpc.iteration._metrics.metrics`: nothing is
computed here) and :func:`acceptance_summary` which criterion was the last to hold over a run's
drives.

The text is comma-separated items (commas inside ``[...]`` belong to the item)::

    rms<=2%                       every channel's in-band rms error % of the target's rms
    rms[CH]<=3%                   ... for channel CH (overrides the all-channel limit there)
    peak<=10%                     |peak achieved - peak target| / peak target, %, every channel
    peak[CH1,CH2]<=5%             ... for these channels
    damage=0.8-1.25               pseudo-damage ratio achieved / target (Basquin m = 5) in [0.8, 1.25]
    damage(m=3)=0.8-1.25          ... with exponent m = 3 (another criterion than m = 5)
    damage[CH]=0.9-1.1            ... the window of channel CH (overrides the all-channel window)

Peaks and pseudo-damage are those of the band-limited responses and target on the test part, as
in the records (``peak_error_pct``, ``damage_ratio``).  A criterion's name is its kind, and for
a damage window with another exponent than :data:`rpc.fatigue.DEFAULT_BASQUIN_EXPONENT` the
exponent: ``rms``, ``peak``, ``damage``, ``damage(m=3)``.  A criterion given for some channels only
checks those.  The rms criterion is always there: without ``rms`` in the text it is the run's
tolerance (``tol_pct``, ``--tol``).
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, field
from typing import Any, Mapping, Sequence

from ..fatigue import DEFAULT_BASQUIN_EXPONENT, damage_key
from ._errors import IterationError

__all__ = ["AcceptCriteria", "Criterion", "parse_accept", "acceptance_summary", "damage_key",
           "accept_message", "accept_line", "ACCEPT_KINDS"]

ACCEPT_KINDS = ("rms", "peak", "damage")
#: the order of the criteria in a record, the summary and the printed lines
_ORDER = {k: i for i, k in enumerate(ACCEPT_KINDS)}
_ITEM = re.compile(r"^(?P<kind>[a-z_]+)\s*(?:\((?P<arg>[^)]*)\))?\s*(?:\[(?P<ch>[^\]]*)\])?\s*"
                   r"(?P<op><=|=)\s*(?P<val>.*)$", re.IGNORECASE)


def _err(item: str, why: str) -> Exception:
    return IterationError(f"--accept {item!r}: {why}")


@dataclass(frozen=True)
class Criterion:
    """One acceptance criterion.

    name : ``rms``, ``peak``, ``damage`` or ``damage(m=M)``
    kind : ``rms`` or ``peak`` (an upper limit in %) or ``damage`` (a window of the ratio)
    limit : the limit of every channel (None: only ``channels``); rms and peak a float (%),
        damage ``(low, high)``
    channels : channel -> its own limit (replaces ``limit`` there)
    m : the Basquin exponent of a damage window (None for rms and peak)
    """

    name: str
    kind: str
    limit: float | tuple[float, float] | None
    channels: Mapping[str, float | tuple[float, float]] = field(default_factory=dict)
    m: float | None = None

    def limits_for(self, chans: Sequence[str]) -> dict[str, Any]:
        """Channel -> limit for the channels of ``chans`` this criterion checks."""
        out = {c: self.limit for c in chans} if self.limit is not None else {}
        out.update({c: v for c, v in self.channels.items() if c in chans})
        return out

    def text(self) -> str:
        """The criterion as ``--accept`` reads it (all-channel limit first)."""
        def one(ch: str | None, lim: Any) -> str:
            head = self.kind + ("" if self.name == self.kind else f"(m={self.m:g})")
            head += "" if ch is None else f"[{ch}]"
            return f"{head}={lim[0]:g}-{lim[1]:g}" if self.kind == "damage" else f"{head}<={lim:g}%"
        parts = [] if self.limit is None else [one(None, self.limit)]
        return ",".join(parts + [one(c, v) for c, v in self.channels.items()])

    def to_dict(self) -> dict[str, Any]:
        lim = lambda v: list(v) if isinstance(v, tuple) else v      # noqa: E731  (JSON form)
        return {"name": self.name, "kind": self.kind, "m": self.m, "limit": lim(self.limit),
                "channels": {c: lim(v) for c, v in self.channels.items()}}

    def evaluate(self, metrics: Mapping[str, Any], chans: Sequence[str]) -> dict[str, Any]:
        """Whether the criterion holds for a drive's ``metrics`` (a record or its dict:
        ``error_pct``, ``peak_error_pct``, ``damage_ratio``), and its worst channel: ``holds``,
        ``worst`` (the channel's value: rms or |peak| error %, or the damage ratio), ``channel``,
        ``limit`` (that channel's), ``unit`` (``%`` or ``ratio``) and, damage, ``m``.  The worst
        channel is the one nearest to or furthest beyond its limit: value / limit for rms and
        peak, ``max(ln(low / r), ln(r / high))`` for a damage window."""
        worst: tuple[float, str, float, Any] | None = None        # (margin, channel, value, limit)
        holds = True
        for c, lim in self.limits_for(chans).items():
            if self.kind == "damage":
                v = float(metrics["damage_ratio"][c][damage_key(self.m)])
                margin = max(math.log(lim[0] / v), math.log(v / lim[1])) if v > 0 else math.inf
                ok = lim[0] <= v <= lim[1]
            else:
                src = metrics["error_pct"] if self.kind == "rms" else metrics["peak_error_pct"]
                v = abs(float(src[c]))
                margin, ok = v / lim, v <= lim
            holds = holds and ok
            if worst is None or margin > worst[0]:
                worst = (margin, c, v, lim)
        _, ch, v, lim = worst if worst is not None else (0.0, None, math.nan, self.limit)
        out = {"holds": bool(holds), "worst": v, "channel": ch,
               "limit": list(lim) if isinstance(lim, tuple) else lim,
               "unit": "ratio" if self.kind == "damage" else "%"}
        if self.kind == "damage":
            out["m"] = self.m
        return out


@dataclass(frozen=True)
class AcceptCriteria:
    """The acceptance criteria of a run (:func:`parse_accept`), in the order rms, peak, damage
    (damage windows by exponent).  Converged means every criterion holds on every channel it
    checks (and the valve current and actuator force within their limits)."""

    criteria: tuple[Criterion, ...]

    def __getitem__(self, name: str) -> Criterion:
        for c in self.criteria:
            if c.name == name:
                return c
        raise KeyError(name)

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(c.name for c in self.criteria)

    def text(self) -> str:
        """The criteria as ``--accept`` reads them (the run's canonical spec)."""
        return ",".join(c.text() for c in self.criteria)

    def damage_exponents(self) -> tuple[float, ...]:
        """The Basquin exponents of the damage windows."""
        return tuple(float(c.m) for c in self.criteria if c.kind == "damage")

    def to_dict(self) -> dict[str, Any]:
        """The JSON form (the run file's ``settings.accept``, the summary's ``accept``)."""
        return {"spec": self.text(), "criteria": [c.to_dict() for c in self.criteria]}

    def evaluate(self, metrics: Mapping[str, Any], chans: Sequence[str]) -> dict[str, dict[str, Any]]:
        """Criterion name -> :meth:`Criterion.evaluate` of a drive's ``metrics``."""
        return {c.name: c.evaluate(metrics, chans) for c in self.criteria}

    def resolved(self, tol_pct: float | None, chans: Sequence[str], default_tol: float) -> tuple["AcceptCriteria", float]:
        """The criteria of a run with channels ``chans``, and its tolerance: the rms criterion's
        all-channel limit is ``tol_pct`` when the text gives none (``default_tol`` when neither
        does); both given and different is refused.  Channels not in ``chans`` are refused."""
        for c in self.criteria:
            bad = [ch for ch in c.channels if ch not in chans]
            if bad:
                raise _err(c.text(), f"unknown channel {bad[0]!r}; the run's channels: {', '.join(chans)}")
        crit = list(self.criteria)
        rms = next((c for c in crit if c.kind == "rms"), None)
        if rms is not None and rms.limit is not None:
            if tol_pct is not None and float(tol_pct) != float(rms.limit):
                raise _err(rms.text(), f"the rms limit {rms.limit:g} % differs from the tolerance "
                                       f"{float(tol_pct):g} % (--tol): give one of them")
            return self, float(rms.limit)
        tol = float(default_tol if tol_pct is None else tol_pct)
        if rms is None:
            crit.insert(0, Criterion("rms", "rms", tol))
        else:
            crit[crit.index(rms)] = Criterion("rms", "rms", tol, dict(rms.channels))
        return AcceptCriteria(tuple(crit)), tol


def _percent(item: str, text: str, what: str) -> float:
    t = text.strip()
    if not t.endswith("%"):
        raise _err(item, f"the {what} limit needs a '%', e.g. {t}%")
    try:
        v = float(t[:-1].strip())
    except ValueError:
        raise _err(item, f"the {what} limit {t!r} is not a percentage") from None
    if not (math.isfinite(v) and v > 0):
        raise _err(item, f"the {what} limit {t} must be finite and above 0 %")
    return v


def _window(item: str, text: str) -> tuple[float, float]:
    parts = text.strip().split("-")
    try:
        lo, hi = (float(p) for p in parts) if len(parts) == 2 else (None, None)
    except ValueError:
        lo = hi = None
    if lo is None or hi is None:
        raise _err(item, "a damage window is LOW-HIGH, ratios achieved/target, e.g. damage=0.8-1.25")
    if not (math.isfinite(lo) and math.isfinite(hi) and 0 < lo < hi):
        raise _err(item, f"the damage window {lo:g}-{hi:g} needs 0 < low < high")
    return lo, hi


def _split(text: str) -> list[str]:
    """``text`` cut at the commas outside ``[...]`` and ``(...)``."""
    out, depth, cur = [], 0, ""
    for ch in text:
        if ch in "[(":
            depth += 1
        elif ch in "])":
            depth -= 1
        if ch == "," and depth == 0:
            out.append(cur)
            cur = ""
        else:
            cur += ch
    return out + [cur]


def parse_accept(text: str) -> AcceptCriteria:
    """The criteria of ``--accept TEXT`` (the module doc gives the syntax); raises
    :class:`~rpc.iteration.IterationError` naming the bad item.  The tolerance, the run's
    channels and the bound of an rms limit (:data:`~rpc.iteration._settings.MAX_TOL_PCT`) are
    joined and checked later (:meth:`AcceptCriteria.resolved`, by :class:`IterationSettings`).

    >>> parse_accept("rms<=2%, damage=0.8-1.25, damage(m=3)[spindle_FL_acc]=0.7-1.4").text()
    'rms<=2%,damage=0.8-1.25,damage(m=3)[spindle_FL_acc]=0.7-1.4'
    """
    if not isinstance(text, str) or not text.strip():
        raise _err(str(text), "no criteria; e.g. --accept 'rms<=2%,damage=0.8-1.25,peak<=10%'")
    found: dict[str, dict[str, Any]] = {}        # name -> {"kind", "m", "limit", "channels"}
    for raw in _split(text):
        item = raw.strip()
        if not item:
            raise _err(text, "an empty item (two commas, or one at an end)")
        mt = _ITEM.match(item)
        if mt is None:
            raise _err(item, "expected rms<=X%, peak<=X%, damage=LOW-HIGH (optionally damage(m=M) "
                             "and [CHANNEL] after the name)")
        kind, arg, chs, op, val = mt["kind"].lower(), mt["arg"], mt["ch"], mt["op"], mt["val"]
        if kind not in ACCEPT_KINDS:
            raise _err(item, f"unknown criterion {kind!r}; known: {', '.join(ACCEPT_KINDS)}")
        m = None
        if kind == "damage":
            m = DEFAULT_BASQUIN_EXPONENT
            if arg is not None:
                a = arg.replace(" ", "").lower()
                try:
                    m = float(a[2:]) if a.startswith("m=") else math.nan
                except ValueError:
                    m = math.nan
                if not (math.isfinite(m) and m > 0):
                    raise _err(item, f"the exponent ({arg}) must be m=M with M > 0, e.g. damage(m=3)")
            if op != "=":
                raise _err(item, "a damage window is given with '=', e.g. damage=0.8-1.25")
            limit: Any = _window(item, val)
        else:
            if arg is not None:
                raise _err(item, f"{kind} takes no ({arg})")
            if op != "<=":
                raise _err(item, f"the {kind} limit is given with '<=', e.g. {kind}<=10%")
            limit = _percent(item, val, kind)
        name = kind if m is None or m == DEFAULT_BASQUIN_EXPONENT else f"damage(m={m:g})"
        entry = found.setdefault(name, {"kind": kind, "m": m, "limit": None, "channels": {}})
        if chs is None:
            if entry["limit"] is not None:
                raise _err(item, f"{name} is given twice for every channel")
            entry["limit"] = limit
            continue
        names = [c.strip() for c in chs.split(",")]
        if not all(names):
            raise _err(item, "an empty channel name in [...]")
        for c in names:
            if c in entry["channels"]:
                raise _err(item, f"{name} is given twice for {c}")
            entry["channels"][c] = limit
    crit = [Criterion(n, e["kind"], e["limit"], e["channels"], e["m"]) for n, e in found.items()]
    crit.sort(key=lambda c: (_ORDER[c.kind], 0 if c.name == c.kind else 1, c.m or 0.0))
    return AcceptCriteria(tuple(crit))


def acceptance_summary(records: Sequence[Any]) -> dict[str, Any]:
    """Over a run's drives (records with ``acceptance``): ``held_from`` (criterion -> the first
    drive of the unbroken run of drives, up to the last one, on which it holds; None when it does
    not hold on the last drive) and ``last_to_hold``, the criterion that held latest (the largest
    ``held_from``; of equals, the later in the order rms, peak, damage), None unless every
    criterion holds on the last drive."""
    recs = [r for r in records if _acc(r)]
    if not recs:
        return {"last_to_hold": None, "held_from": {}}
    held: dict[str, int | None] = {}
    for name in _acc(recs[-1]):
        k = None
        for r in reversed(recs):
            if not _acc(r).get(name, {}).get("holds"):
                break
            k = _it(r)
        held[name] = k
    last = None
    if held and all(v is not None for v in held.values()):
        last = max(held, key=lambda n: (held[n], list(held).index(n)))
    return {"last_to_hold": last, "held_from": held}


def _acc(r: Any) -> Mapping[str, Any] | None:
    return r.get("acceptance") if isinstance(r, Mapping) else r.acceptance


def _it(r: Any) -> int:
    return int(r["iteration"] if isinstance(r, Mapping) else r.iteration)


def accept_line(name: str, a: Mapping[str, Any]) -> str:
    """``damage 0.83 at spindle_FL_acc within 0.8-1.25`` or ``rms 1.92 % at spindle_FL_acc <= 2 %``
    (the worst channel: rms error, |peak error|) for one criterion's record entry."""
    if a.get("channel") is None:
        return f"{name}: no channel"
    lim = a["limit"]
    if a["unit"] == "ratio":
        where = "within" if a["holds"] else "outside"
        return f"{name} {a['worst']:.3f} at {a['channel']} {where} {lim[0]:g}-{lim[1]:g}"
    return f"{name} {a['worst']:.2f} % at {a['channel']} {'<=' if a['holds'] else '>'} {lim:g} %"


def accept_message(acceptance: Mapping[str, Mapping[str, Any]], failing_only: bool = False) -> str:
    """The criteria of a drive in one clause (``failing_only``: those that do not hold, then the
    names of those that do)."""
    if not failing_only:
        return "; ".join(accept_line(n, a) for n, a in acceptance.items())
    bad = [accept_line(n, a) for n, a in acceptance.items() if not a["holds"]]
    good = [n for n, a in acceptance.items() if a["holds"]]
    return "; ".join(bad) + (f" ({', '.join(good)} {'hold' if len(good) > 1 else 'holds'})" if good else "")
