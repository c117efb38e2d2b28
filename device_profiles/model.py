"""Pydantic models of a GPU profile data file (one TOML file per GPU configuration)."""

from __future__ import annotations

from typing import Literal

from pydantic import BaseModel, ConfigDict, Field, model_validator

Benchmark = Literal["manhattan30", "manhattan31", "trex"]
Gles = Literal["2.0", "3.0", "3.1", "3.2"]
# the game is OpenGL ES 3.0 (GLSL ES 3.00 shaders): a GPU whose drivers stop at 2.0 cannot run it
MIN_GLES = "3.0"
SourceType = Literal[
    "review-site measurement or statement",
    "secondary report",
    "aggregator / third-party table",
    "vendor claim",
    "projection (not measured)",
    "derived (arithmetic on the cited figures)",
    "derived (family default)",
    "assumption (not in the figures tables)",
]
# a figure nobody in the shared data publishes (a commonly cited clock, a guessed anchor shape): kept
# apart from the derived ones so that `fidelity devices` can say how much of a profile is assumed
ASSUMPTION: SourceType = "assumption (not in the figures tables)"


class _Strict(BaseModel):
    # schemas built at the first validation, not at import: a load from the store's cache
    # (device_profiles.profile_cache) validates nothing and builds none
    model_config = ConfigDict(extra="forbid", frozen=True, defer_build=True)


class Figure(_Strict):
    """A number with its provenance: either a published source or a stated derivation."""

    value: float
    unit: str
    source: str = Field(description="URL of the publication, or 'derived'")
    source_type: SourceType
    note: str = ""
    derivation: str | None = Field(
        default=None, description="How the value was derived, when it is not published as such"
    )

    @model_validator(mode="after")
    def _provenance(self) -> Figure:
        is_derived = (self.source_type.startswith("derived") or self.source_type == ASSUMPTION
                      or self.source == "derived")
        if is_derived and not self.derivation:
            raise ValueError("a derived or assumed figure must say where it comes from ('derivation')")
        if not is_derived and not self.source.startswith("http"):
            raise ValueError("a published figure needs its source URL")
        return self


class DeviceSpec(_Strict):
    """A typical device that ships this GPU: what it renders to and what powers it."""

    name: str
    soc: str
    resolution: tuple[int, int] = Field(description="native display resolution, long x short side")
    refresh_hz: int = 60
    form_factor: Literal["phone", "tablet", "devkit"] = "phone"
    battery_wh: Figure


class BenchmarkResult(_Strict):
    """A published offscreen 1080p GFXBench result, one device, one source row."""

    benchmark: Benchmark
    fps: float
    device: str
    source: str
    source_type: SourceType
    weight: float = Field(1.0, ge=0.0, le=1.0, description="trust in the fit (by source type)")
    samples: int | None = Field(
        None,
        ge=1,
        description="device entries behind an aggregate median (user submissions); None for a "
        "measurement of one device",
    )
    pools: list[str] | None = Field(
        default=None,
        description="profile ids of the configurations a median pools when its source names no core "
        "count; such a row is a cross-check of the fleet mix, never a fitting point or an anchor",
    )
    note: str = ""
    derivation: str | None = Field(
        default=None,
        description="for a result derived from published rows (a published ratio to another "
        "device's result): the arithmetic and the rows it uses",
    )

    @model_validator(mode="after")
    def _pooled(self) -> BenchmarkResult:
        if self.pools and self.weight != 0.0:
            raise ValueError("a median pooling configurations is a cross-check: weight must be 0")
        if self.source_type.startswith("derived") and not (self.derivation or self.note):
            raise ValueError("a derived result must say how ('derivation', or the conversion in 'note')")
        return self

    @property
    def source_kind(self) -> Literal["review", "aggregate"]:
        """Review-like measurements and aggregator medians are fitted as separate sources."""
        return "review" if self.samples is None else "aggregate"


class SustainedFigure(_Strict):
    """A published sustained-vs-peak performance observation."""

    ratio: float = Field(gt=0.0, le=1.0, description="sustained performance / peak performance")
    minutes: float = Field(gt=0.0, description="how long the load ran before 'sustained'")
    device: str
    what: str
    source: str
    source_type: SourceType
    tolerance: float = Field(
        0.08, gt=0.0, description="absolute error on the ratio the simulator must stay within"
    )
    note: str = ""


class PowerSpec(_Strict):
    """GPU power: what the silicon draws at its top DVFS step under full load."""

    gpu_peak_w: Figure
    soc_idle_w: float = Field(0.35, description="SoC + DRAM static power at idle clocks")
    cpu_game_w: float = Field(0.9, description="CPU power of the game thread set, pre-throttle")
    display_w: float = Field(0.8, description="display and rest of device, game running")


class ThermalSpec(_Strict):
    """Thermal envelope of the typical device (the simulator fits the RC network to it)."""

    throttle_c: float = Field(description="SoC temperature at which the OS drops DVFS steps")
    hysteresis_c: float = 3.0
    family_sustained_ratio: float = Field(
        0.75,
        gt=0.0,
        le=1.0,
        description="sustained/peak GPU performance assumed when no sustained figure is listed",
    )
    basis: str = Field(description="where these thermal figures come from (family default or data)")
    skin_tau_s: float = Field(240.0, description="time constant of the skin/chassis node")
    soc_tau_s: float = Field(12.0, description="time constant of the die/package node")


class CpuSpec(_Strict):
    """CPU-side cost of submitting a frame."""

    draw_call_us: Figure
    frame_fixed_ms: float = Field(4.0, description="game logic and animation per frame")


class Calibration(_Strict):
    """Written by `fidelity calibrate`: the fitted efficiency and the resulting predictions."""

    efficiency: float = Field(description="fitted architecture efficiency (ALU and texture)")
    arch_key: str
    predicted_fps: dict[str, float]
    fitted_benchmarks: list[str]


class Anchor(_Strict):
    """A profile whose throughput rates are derived from one benchmark result, because its spec
    figures are missing or disagree: `fidelity calibrate` scales the rates (in the proportions of
    `shape`) until the calibrated model predicts the profile's results of `benchmark`."""

    benchmark: Benchmark
    reason: str = Field(description="why the specs cannot be used as they are")
    shape: str = Field(description="where the shape rates (their proportions) come from")
    shape_source_type: SourceType = Field(
        ASSUMPTION, description="how sourced the shape is: an assumption unless its figures are cited")
    pooled: bool = Field(
        False, description="the anchor median names no core count and may mix configurations: the "
        "profile is anchored on a mix, stated in `fidelity devices`")
    shape_fp32_gflops: float = Field(gt=0.0)
    shape_texel_rate_gtexels: float = Field(gt=0.0)
    shape_bandwidth_gbs: float = Field(gt=0.0)
    scale: float = Field(1.0, gt=0.0, description="written by calibrate: rates = scale x shape rates")


class GpuProfile(_Strict):
    """One GPU configuration (GPU IP plus core count and clock as shipped)."""

    id: str = Field(pattern=r"^[a-z0-9][a-z0-9\-]*$")
    name: str
    vendor: Literal["Qualcomm", "Arm", "Imagination", "Apple", "NVIDIA", "Samsung", "Generic"]
    family: Literal["adreno", "mali", "powervr", "apple", "tegra", "xclipse", "generic"]
    series: str = Field(description="architecture group sharing one fitted efficiency")
    generation: int = Field(description="architecture generation within the vendor, for ordering")
    model_key: float = Field(description="ordering key within the family: bigger = newer/faster")
    released: int
    segment: Literal["low", "mid", "high"] = Field(
        description="market segment in its release year: high = the vendor's flagship line, "
        "low and mid below it"
    )
    segment_basis: str = Field(description="why this segment (SoC line, price class)")
    gles: Gles = Field(description="highest OpenGL ES version its drivers expose")
    gles_basis: str = Field(description="where the API support comes from")
    renderer_strings: list[str] = Field(description="GL_RENDERER strings it reports exactly")
    core_count: int | None = None
    fp32_gflops: Figure
    fp16_ratio: Figure
    texel_rate_gtexels: Figure
    bandwidth_gbs: Figure
    max_clock_mhz: Figure
    dvfs_mhz: list[int] = Field(min_length=2, description="DVFS steps, ascending, last = max")
    dvfs_basis: str = Field(description="where the DVFS steps come from (published or derived)")
    devices: list[DeviceSpec] = Field(min_length=1)
    power: PowerSpec
    thermal: ThermalSpec
    cpu: CpuSpec
    benchmarks: list[BenchmarkResult] = []
    sustained: list[SustainedFigure] = []
    anchor: Anchor | None = None
    notes: str = ""
    calibration: Calibration | None = None

    @model_validator(mode="after")
    def _dvfs(self) -> GpuProfile:
        if sorted(self.dvfs_mhz) != self.dvfs_mhz or len(set(self.dvfs_mhz)) != len(self.dvfs_mhz):
            raise ValueError("dvfs_mhz must be strictly ascending")
        if abs(self.dvfs_mhz[-1] - self.max_clock_mhz.value) > 1.0:
            raise ValueError("the last DVFS step must equal max_clock_mhz")
        return self

    @property
    def supported(self) -> bool:
        """Whether the game (OpenGL ES 3.0) can run on it at all."""
        return float(self.gles) >= float(MIN_GLES)

    @property
    def unsupported_reason(self) -> str | None:
        if self.supported:
            return None
        return (f"{self.name} supports OpenGL ES {self.gles} only; the game needs OpenGL ES "
                f"{MIN_GLES} ({self.gles_basis})")

    @property
    def device(self) -> DeviceSpec:
        """The reference device the simulator models."""
        return self.devices[0]
