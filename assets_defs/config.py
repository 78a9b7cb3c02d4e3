"""The assets' Dagster configs, built from the settings dataclasses of :mod:`motion.settings`,
and the up-front check of a run's config.

:func:`settings_config` turns settings classes into a ``dagster.Config`` with one field per
setting, empty by default. An empty field takes the data set's default from ``dataset.toml``
(the model's table ``[defaults.<model>]`` first, then ``[defaults]``), else the library
default, so the three never disagree and every setting can be given in all three places.
Choices become enums (a drop-down in the launchpad, checked by Dagster before the run starts);
bounds are checked by the settings class itself, also before the run's first step
(:func:`check_run_config`).
"""

import enum
import inspect
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any, ClassVar, Optional

import dagster as dg
import numpy as np
import pydantic
from pydantic import Field

from motion.baselines.registry import BASELINES
from motion.models.hmm.record import CANDIDATE_PAIRS_ABOVE as HMM_CANDIDATE_PAIRS_ABOVE
from motion.settings import (
    RESEARCH_SAMPLE,
    RESEARCH_SEED,
    APSettings,
    SegmentationSettings,
    Settings,
    bounds_text,
)
from motion.similarity.matrices import Similarity, research_sample
from motion.similarity.memory import MemoryBudgetError, check_fits


class SettingsConfig(dg.Config):
    """Base of the configs built by :func:`settings_config`."""

    settings_classes: ClassVar[tuple[type[Settings], ...]] = ()

    def settings(self, cls: type[Settings], source, model: str | None = None) -> Settings:
        """The ``cls`` settings of this run: each field as given, else the data set's default
        (``source``: a :class:`motion.data.capture.Dataset` or anything else with its
        ``defaults``), else the library's."""
        defaults: Mapping = source.defaults
        given = {name: getattr(self, name, None) for name in cls.names()}
        return cls.resolve(defaults, model, **given)


def settings_config(
    name: str,
    *classes: type[Settings],
    base: type[dg.Config] = dg.Config,
    exclude: tuple[str, ...] = (),
    doc: str = "",
) -> type[SettingsConfig]:
    """A Dagster config class ``name`` with the fields of the settings ``classes`` (less
    ``exclude``) on top of ``base``'s own fields."""
    fields: dict[str, Any] = {}
    names = []
    for cls in classes:
        for setting in cls.__dataclass_fields__.values():
            if setting.name in exclude:
                continue
            meta = setting.metadata
            kind: Any = type(setting.default)
            if meta["choices"]:
                choices = {choice: choice for choice in meta["choices"]}
                kind = enum.Enum(f"{name}_{setting.name}", choices, type=str)
            bounds = bounds_text(meta)
            description = (
                f"{meta['description']}{f' ({bounds})' if bounds else ''}; empty: the data "
                f"set's default, else {setting.default!r}"
            )
            # Optional[...] rather than "kind | None": the type is built at run time
            fields[setting.name] = (Optional[kind], Field(default=None, description=description))  # noqa: UP045
            names.append((cls, setting.name))

    def check(value, info):
        if value is None:
            return None
        owner = next(cls for cls, field_name in names if field_name == info.field_name)
        owner.checked(info.field_name, value)
        return value

    validators = {}
    if names:
        validators["_check_settings"] = pydantic.field_validator(*[n for _, n in names])(check)
    config = pydantic.create_model(
        name,
        __base__=(base, SettingsConfig) if base is not dg.Config else SettingsConfig,
        __doc__=doc or (base.__doc__ if base is not dg.Config else None),
        __module__=__name__,
        __validators__=validators,
        **fields,
    )
    config.settings_classes = classes
    return config


SegmentsConfig = settings_config(
    "SegmentsConfig", SegmentationSettings, doc="Segmentation settings (motion.settings)."
)


class DistanceFields(dg.Config):
    """Where the distances of a model that distributes them run (``MotionModel.distributes``):
    not a setting of S, which is the same wherever it is computed."""

    scheduler_address: str = Field(
        default="",
        description="a Dask scheduler (e.g. tcp://10.0.0.5:8786) whose workers score this "
        "similarity's distances in blocks; empty: DASK_SCHEDULER_ADDRESS, else this process",
    )


class Pairs(enum.Enum):
    """Which pairs a similarity with candidate pairs computes (see :class:`CandidatePairFields`)."""

    auto = "auto"
    all = "all"
    candidates = "candidates"


class CandidatePairFields(dg.Config):
    """Which pairs of a model with candidate pairs (``MotionModel.candidate_pairs``) its
    similarity computes: not a setting of S, whose values are the same either way."""

    pairs: Pairs = Field(
        default=Pairs.auto,
        description="'all': the dense n x n similarity; 'candidates': only the pairs the "
        "clusterings ask for (AP's candidate exemplars, samples; HAC, which needs every pair, "
        "is skipped); 'auto': all while the dense similarity fits the memory budget, up to the "
        f"model's size rule (the HMM: {HMM_CANDIDATE_PAIRS_ABOVE:,} segments) and while its "
        "components (the fusion's) are dense",
    )


class DistanceAndPairFields(DistanceFields, CandidatePairFields):
    """Both of the above."""


def pairs_choice(config) -> str:
    """The ``pairs`` of a similarity's config: "auto", "all" or "candidates" ("all" for a
    model without candidate pairs)."""
    return Pairs(getattr(config, "pairs", Pairs.all)).value


def model_configs(model) -> tuple[type[SettingsConfig], type[SettingsConfig]]:
    """The configs of a motion model's ``<id>_models`` and ``<id>_similarity`` assets, from its
    fit and similarity settings classes (:class:`motion.models.MotionModel`); the similarity's
    has ``scheduler_address`` too when the model distributes its distances, and ``pairs`` when
    it has candidate pairs."""
    pairs = model.candidate_pairs is not None
    if model.distributes:
        base = DistanceAndPairFields if pairs else DistanceFields
    else:
        base = CandidatePairFields if pairs else dg.Config
    return _config_of(model.fit_settings), _config_of(model.similarity_settings, base)


_CONFIGS: dict[tuple[type[Settings], type[dg.Config]], type[SettingsConfig]] = {}


def _config_of(cls: type[Settings], base: type[dg.Config] = dg.Config) -> type[SettingsConfig]:
    """One config class per settings class (``DMPSettings`` -> ``DMPConfig``) and base."""
    if (cls, base) not in _CONFIGS:
        name = f"{cls.__name__.removesuffix('Settings')}Config"
        _CONFIGS[cls, base] = settings_config(
            name, cls, base=base, doc=(cls.__doc__ or "").split("\n")[0]
        )
    return _CONFIGS[cls, base]


class _APAssetFields(dg.Config):
    """Affinity Propagation: the preference and the message-passing options."""

    incremental: bool = Field(
        default=False,
        description="ap_* assets: warm-start from the last run's messages also when segments "
        "were added or removed (fewer iterations, but the answer can differ from a cold run's)",
    )
    level: int = Field(
        default=0,
        ge=0,
        description="a level instead of the preference: AP where it gives this many clusters "
        "(the middle of the preference sweep's widest run of that count; `motion levels "
        "DATASET` and preference_sweep_<model> list them); 0: the preference decides",
    )


APConfig = settings_config("APConfig", APSettings, base=_APAssetFields)


class _APColumnsFields(_APAssetFields):
    """Affinity Propagation: the preference, the message-passing options, and where the
    columns of candidate pairs are computed."""

    scheduler_address: str = Field(
        default="",
        description="on a similarity of candidate pairs (pairs 'candidates', or 'auto' at "
        "scale): a Dask scheduler whose workers compute the columns leveraged AP asks for; "
        "empty: DASK_SCHEDULER_ADDRESS, else this process",
    )


# the ap_<id> config of a model that distributes its distances (MotionModel.distributes)
APDistanceConfig = settings_config("APDistanceConfig", APSettings, base=_APColumnsFields)


def ap_options(config: SettingsConfig, source, model: str) -> dict:
    """AP's message-passing options (keyword arguments) of a config with AP's fields."""
    return config.settings(APSettings, source, model).options()


class ResearchFields(dg.Config):
    """The sample a research asset (experiments, sweep, subset check) runs on at scale."""

    research_sample: int = Field(
        default=RESEARCH_SAMPLE,
        ge=2,
        description="above this many segments, run on a seeded sample of this many (the main "
        "clusterings always see every segment)",
    )
    research_seed: int = Field(default=RESEARCH_SEED, description="seed of that sample")


@dataclass(frozen=True)
class ResearchSubset:
    """What a research asset runs on: ``similarity`` (all segments, or the sample),
    ``indices`` (m,) of the sample in the full similarity (None: every segment), ``note``
    saying so ("" for every segment) for the log, the metadata, MLflow and the report, and the
    sample's ``seed``."""

    similarity: Similarity
    indices: np.ndarray | None
    note: str
    seed: int

    @property
    def params(self) -> dict:
        """MLflow params: the sample's size and seed (none for every segment)."""
        if self.indices is None:
            return {}
        return {"research_sample": len(self.indices), "research_seed": self.seed}

    @property
    def metadata(self) -> dict:
        """The Dagster metadata entry saying so (none for every segment)."""
        return {"research_sample": self.note} if self.note else {}


def research_subset(context, config: ResearchFields, similarity: Similarity) -> ResearchSubset:
    """``similarity`` restricted to the research sample when it has more segments than
    ``config.research_sample`` (logged once)."""
    n, at_most, seed = len(similarity), config.research_sample, config.research_seed
    indices = research_sample(n, at_most, seed)
    if indices is None:
        # candidate pairs: every pair of the few segments, computed here
        whole = similarity if similarity.dense else similarity.subset(np.arange(n))
        return ResearchSubset(whole, None, "", seed)
    note = (
        f"on a seeded sample of {at_most} of {n} segments (research_sample {at_most}, seed "
        f"{seed}): above that size this asset's cost grows too fast for every segment"
    )
    context.log.info(f"{context.asset_key.to_user_string()} {note}")
    return ResearchSubset(similarity.subset(indices), indices, note, seed)


def check_memory(step: str, kind: str, n: int) -> None:
    """Stop ``step`` before it allocates when its dense arrays on ``n`` segments exceed the
    memory budget (:mod:`motion.similarity.memory`): a Dagster failure whose one line says what it
    needs and the budget."""
    try:
        check_fits(step, kind, n)
    except MemoryBudgetError as error:
        raise dg.Failure(description=str(error)) from None


class BaselineConfig(dg.Config):
    """A baseline cut at a number of clusters."""

    n_clusters: int = Field(
        default=0, ge=0, description="clusters to cut at; 0 = as many as AP found"
    )


# the Dagster config of each baseline, by the settings class it takes (see
# motion.baselines.registry)
BASELINE_CONFIGS: dict[type[Settings], type[dg.Config]] = {
    cls: settings_config(
        f"{cls.__name__.removesuffix('Settings').removeprefix('No')}BaselineConfig",
        cls,
        base=BaselineConfig,
    )
    for cls in dict.fromkeys(baseline.settings for baseline in BASELINES)
}


def config_class(asset: dg.AssetsDefinition) -> type[dg.Config] | None:
    """The ``dagster.Config`` class of an asset's ``config`` argument, if it has one (None for
    an asset a run's selection leaves out, which its job holds without its op)."""
    if not asset.is_executable:
        return None
    parameter = inspect.signature(asset.op.compute_fn.decorated_fn).parameters.get("config")
    if parameter is None or not isinstance(parameter.annotation, type):
        return None
    return parameter.annotation if issubclass(parameter.annotation, dg.Config) else None


def check_run_config(run_config: dict, assets: list[dg.AssetsDefinition]) -> None:
    """Validate every asset's config in ``run_config`` (the run's ``ops`` section) up front.

    Dagster checks config types when a run is launched, but bounds and value checks (damping
    in [0.5, 1), a preference that is not a number) only when the asset's own step starts,
    after every upstream step has run. The first step of a run calls this instead, so that a
    setting that cannot work fails the run at once, naming the asset and the field.
    """
    classes = {key.to_user_string(): config_class(asset) for asset in assets for key in asset.keys}
    problems = []
    for name, section in sorted((run_config.get("ops") or {}).items()):
        config_type = classes.get(name)
        if config_type is None or not isinstance(section, dict):
            continue
        try:
            config_type(**(section.get("config") or {}))
        except pydantic.ValidationError as error:
            for item in error.errors():
                field = ".".join(str(part) for part in item["loc"]) or "config"
                message = item["msg"].removeprefix("Value error, ")
                problems.append(f"{name}.{field} = {item.get('input')!r}: {message}")
    if problems:
        raise ValueError("run config: " + "; ".join(problems))
