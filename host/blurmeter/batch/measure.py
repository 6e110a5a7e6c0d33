"""One image file measured with every estimator of a batch: one record each, never raising."""

from __future__ import annotations

from .records import ImageRecord

__all__ = ["estimator_specs", "estimator_instances", "analyze_file", "measure_file"]


def estimator_specs(estimators) -> list[tuple[str, dict]]:
    """``[(name, params)]`` of estimators given as names, specs (``"NAME:key=value"``) or
    ``(name, params)`` pairs; the parameters travel with the name to every worker."""
    from ..estimators import parse_estimator_spec

    out = []
    for e in estimators:
        if isinstance(e, str):
            out.append(parse_estimator_spec(e))
        else:
            name, params = e
            out.append((name, dict(params or {})))
    return out


def estimator_instances(estimators, options) -> tuple:
    """Estimator instances of names, specs, ``(name, params)`` pairs or instances."""
    from ..estimators import Estimator, get_estimator

    if all(isinstance(e, Estimator) for e in estimators):
        return tuple(estimators)
    return tuple(get_estimator(name, options, **params) for name, params in estimator_specs(estimators))


def analyze_file(path: str, velocity: float, options=None) -> ImageRecord:
    """Read and analyse one image file with the MAQ pipeline; never raises for a bad file."""
    return measure_file(path, velocity, options, ("maq",))[0]


def measure_file(path: str, velocity: float, options=None, estimators=("maq",)) -> list[ImageRecord]:
    """Read one image file once and measure it with every estimator: one record each.

    ``options``: the pipeline options (None: the reference preset). ``estimators``: names,
    specs, ``(name, params)`` pairs or Estimator instances. Never raises for a bad file:
    every record then carries the read error.
    """
    from ..imageio import ImageReadError, read_image
    from ..measurement import measure_each
    from ..pipeline import PipelineOptions

    options = options if options is not None else PipelineOptions()
    estimators = estimator_instances(estimators, options)
    try:
        image = read_image(path)
    except ImageReadError as exc:
        error = exc.reason if hasattr(exc, "reason") else str(exc)
        return [ImageRecord(path=str(path), velocity=float(velocity), error=error, estimator=est.name,
                            params=None if est.pipeline_value else est.params())
                for est in estimators]
    # What the crop holds is measured once per image, for every estimator.
    return [ImageRecord.of_measurement(m, path, velocity) for m in measure_each(image, options, estimators)]
