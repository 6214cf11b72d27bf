"""The network configuration and its presets (``/work/notes/config.md``; Rust: ``src/dmio/config.rs``).

The JSON form is the Rust one (``src/dmio/config_json.rs``, ``Config::to_json``): the switches,
``update`` ("residual" | "bridge"), ``bridge`` ("linear" | "square_root"), ``schedule``,
``training`` ("teacher_forced" | "self_fed"), ``reproject``, ``train_iters``, ``infer_iters``,
``max_disp``, ``preset`` at the top level and the widths nested under ``widths``. Here the widths
are flat attributes of the dataclass (``cfg.stem``, ``cfg.context``, ...). ``Config.to_json``
writes that format (keys sorted, compact), ``Config.from_json`` reads it back strictly (every
field required, unknown fields are errors) and validates; errors name the field as Rust does
(``widths.stem``, ``schedule.tau``).
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field, fields, replace


def make_divisible(v: float, divisor: int = 8) -> int:
    """timm's ``round_channels`` rounding (config.md): at least ``divisor``, nearest multiple,
    bumped up one step if rounding lost more than 10 %."""
    new = max(divisor, int(v + divisor / 2) // divisor * divisor)
    return new + divisor if new < 0.9 * v else new


# MobileNetV2 stage widths of timm's first six stages (spec §5.1) and IGEV's grouping.
STAGE_WIDTHS = (16, 24, 32, 64, 96, 160)


@dataclass
class Config:
    preset: str = "igev"
    # Switches (paper Table 1).
    channel_attention: bool = False
    ffn: bool = False
    smish: bool = False
    time_encoder: bool = False
    agent_attention: bool = False
    hide_free: bool = False
    update: str = "residual"  # "residual" (IGEV δ + Δ) or "bridge" (DMIO D0 + v)
    bridge: str = "linear"  # "linear" or "square_root"
    schedule: dict = field(default_factory=lambda: {"kind": "sigmoid", "start": -3.0, "end": 3.0, "tau": 1.1})
    training: str = "self_fed"  # "self_fed" or "teacher_forced"
    reproject: bool = False
    train_iters: int = 22
    infer_iters: int = 32
    max_disp: int = 192
    # Widths.
    mobilenet_multiplier: float = 1.0
    stem: tuple = (32, 48)
    groups: int = 8
    context: tuple = (64, 96, 128)
    motion: int = 64
    head: int = 256
    mask: int = 32
    spx4: int = 24
    heads: int = 4
    agent_grid: int = 7
    time_hidden: int = 512

    # ---- presets ----------------------------------------------------------------------------

    @staticmethod
    def igev() -> "Config":
        return Config()

    @staticmethod
    def dmio() -> "Config":
        return replace(Config.igev(), preset="dmio", channel_attention=True, smish=True, time_encoder=True,
                       agent_attention=True, update="bridge", training="teacher_forced")

    @staticmethod
    def tiny() -> "Config":
        return replace(Config.dmio(), preset="tiny", train_iters=8, infer_iters=8, max_disp=96,
                       mobilenet_multiplier=0.5, stem=(16, 16), groups=8, context=(32, 48, 64), motion=32,
                       head=64, mask=16, spx4=16, heads=4, agent_grid=7, time_hidden=256)

    @staticmethod
    def igev_tiny() -> "Config":
        """The igev switches at the tiny widths and iteration counts (fixture ``igev_tiny``; not a
        Rust preset, so its ``preset`` field is ``"igev"``): every DMIO switch off, residual rule,
        self-fed, linear bridge and the sigmoid(−3, 3, 1.1) schedule (both unused); tiny's max_disp 96."""
        return replace(Config.tiny(), preset="igev", channel_attention=False, ffn=False, smish=False,
                       time_encoder=False, agent_attention=False, hide_free=False, update="residual",
                       bridge="linear", schedule={"kind": "sigmoid", "start": -3.0, "end": 3.0, "tau": 1.1},
                       training="self_fed", reproject=False)

    @staticmethod
    def preset_named(name: str) -> "Config":
        try:
            return {"igev": Config.igev, "dmio": Config.dmio, "tiny": Config.tiny}[name]()
        except KeyError:
            raise ValueError(f"config field 'preset': unknown preset {name!r} (igev, dmio, tiny)") from None

    # ---- derived widths ---------------------------------------------------------------------

    @property
    def hidden(self) -> int:
        return self.context[2]

    @property
    def levels(self) -> int:
        """Disparity levels at 1/4 resolution."""
        return self.max_disp // 4

    @property
    def trunk_stem(self) -> int:
        return make_divisible(32 * self.mobilenet_multiplier)

    @property
    def trunk(self) -> tuple:
        """Trunk output widths ``(c2, c4, c8, c16, c32)`` of block0..block4 (block3 ends with
        stage 4's width)."""
        w = [make_divisible(c * self.mobilenet_multiplier) for c in STAGE_WIDTHS]
        return (w[0], w[1], w[2], w[4], w[5])

    @property
    def features(self) -> tuple:
        """Widths of the feature list used by aggregation: ``(F4, x8', x16', x32)``."""
        _, c4, c8, c16, c32 = self.trunk
        return (2 * c4 + self.stem[1], 2 * c8, 2 * c16, c32)

    @property
    def cor_planes(self) -> int:
        return 2 * 9 * (self.groups + 1)

    # ---- JSON -------------------------------------------------------------------------------

    def to_dict(self) -> dict:
        d = {f.name: getattr(self, f.name) for f in fields(Config) if f.name not in WIDTHS}
        d["schedule"] = dict(self.schedule)
        w = {name: getattr(self, name) for name in WIDTHS}
        w["stem"] = list(self.stem)
        w["context"] = list(self.context)
        d["widths"] = w
        return d

    def to_json(self) -> str:
        return json.dumps(self.to_dict(), sort_keys=True, separators=(",", ":"))

    @staticmethod
    def from_json(text: str) -> "Config":
        try:
            d = json.loads(text)
        except ValueError as e:
            raise ValueError(f"config field 'config': not JSON: {e}") from None
        top = _Fields(d, "")
        w = _Fields(top.take("widths"), "widths.")
        kw = {"mobilenet_multiplier": w.number("mobilenet_multiplier"), "stem": w.counts("stem", 2),
              "context": w.counts("context", 3)}
        for name in WIDTHS:
            if name not in kw:
                kw[name] = w.count(name)
        w.finish()
        s = _Fields(top.take("schedule"), "schedule.")
        kind = s.text("kind")
        if kind == "linear":
            schedule = {"kind": "linear"}
        elif kind == "sigmoid":
            schedule = {"kind": "sigmoid", "start": s.number("start"), "end": s.number("end"), "tau": s.number("tau")}
        else:
            raise ValueError(f"config field 'schedule.kind': unknown schedule {kind!r}")
        s.finish()
        kw["schedule"] = schedule
        kw["preset"] = top.text("preset")
        for name in ("channel_attention", "ffn", "smish", "time_encoder", "agent_attention", "hide_free", "reproject"):
            kw[name] = top.flag(name)
        for name, allowed in (("update", ("residual", "bridge")), ("bridge", ("linear", "square_root")),
                              ("training", ("teacher_forced", "self_fed"))):
            kw[name] = top.text(name)
            if kw[name] not in allowed:
                raise ValueError(f"config field {name!r}: unknown value {kw[name]!r} ({' | '.join(allowed)})")
        for name in ("train_iters", "infer_iters", "max_disp"):
            kw[name] = top.count(name)
        top.finish()
        c = Config(**kw)
        c.validate()
        return c

    def validate(self) -> None:
        def bad(name, problem):
            raise ValueError(f"config field {name!r}: {problem}")

        if self.update not in ("residual", "bridge"):
            bad("update", "must be 'residual' or 'bridge'")
        if self.bridge not in ("linear", "square_root"):
            bad("bridge", "must be 'linear' or 'square_root'")
        if self.training not in ("self_fed", "teacher_forced"):
            bad("training", "must be 'self_fed' or 'teacher_forced'")
        kind = self.schedule.get("kind")
        if kind == "sigmoid":
            if not (self.schedule["tau"] > 0 and self.schedule["end"] > self.schedule["start"]):
                bad("schedule", "sigmoid needs tau > 0 and end > start")
        elif kind != "linear":
            bad("schedule", "kind must be 'linear' or 'sigmoid'")
        if self.time_encoder != (self.update == "bridge"):
            bad("update", "the bridge update rule and the time encoder go together")
        if self.ffn and not self.channel_attention:
            bad("ffn", "the FFN sits inside the channel attention")
        if self.max_disp <= 0 or self.max_disp % 32:
            bad("max_disp", "must be a positive multiple of 32 (D = max_disp/4 is halved three times)")
        if self.features[0] % self.groups:
            bad("groups", f"must divide the descriptor width {self.features[0]}")
        if self.hidden % self.heads:
            bad("heads", f"must divide the hidden width {self.hidden}")
        for name in ("train_iters", "infer_iters", "motion", "head", "mask", "spx4", "agent_grid", "time_hidden"):
            if getattr(self, name) < 1:
                bad(name, "must be at least 1")


WIDTHS = ("mobilenet_multiplier", "stem", "groups", "context", "motion", "head", "mask", "spx4", "heads",
          "agent_grid", "time_hidden")


class _Fields:
    """The fields of one JSON object, taken one by one; ``finish`` reports any left over."""

    def __init__(self, value, prefix: str):
        if not isinstance(value, dict):
            raise ValueError(f"config field {prefix.rstrip('.') or 'config'!r}: must be a JSON object")
        self.map, self.prefix = dict(value), prefix

    def _bad(self, key, problem):
        raise ValueError(f"config field {self.prefix + key!r}: {problem}")

    def take(self, key):
        if key not in self.map:
            self._bad(key, "missing")
        return self.map.pop(key)

    def flag(self, key) -> bool:
        v = self.take(key)
        if not isinstance(v, bool):
            self._bad(key, "must be true or false")
        return v

    def text(self, key) -> str:
        v = self.take(key)
        if not isinstance(v, str):
            self._bad(key, "must be a string")
        return v

    def number(self, key) -> float:
        v = self.take(key)
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            self._bad(key, "must be a number")
        return float(v)

    def count(self, key) -> int:
        v = self.take(key)
        if isinstance(v, bool) or not isinstance(v, int) or v < 0:
            self._bad(key, "must be a non-negative integer")
        return v

    def counts(self, key, n: int) -> tuple:
        v = self.take(key)
        if not (isinstance(v, list) and len(v) == n and all(isinstance(x, int) and not isinstance(x, bool) and x >= 0
                                                             for x in v)):
            self._bad(key, f"must be an array of {n} non-negative integers")
        return tuple(v)

    def finish(self) -> None:
        for key in self.map:
            self._bad(key, "unknown field")
