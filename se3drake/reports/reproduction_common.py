"""Shared pieces of the reproduction report: the thesis reference, number formatting,
scenario paths, figure links and Drake's version.
"""

from pathlib import Path

from se3drake.core.files import shipped


THESIS = "diagrams/thesis"


def _fmt(v, nd=3):
    if v is None:
        return "never"
    if isinstance(v, float):
        if v != 0 and (abs(v) < 1e-3 or abs(v) >= 1e4):
            return f"{v:.2e}"
        return f"{v:.{nd}f}"
    return str(v)


def _scenario_path(name):
    return shipped(f"{THESIS}/{name}.yaml")


def _figures_link(figures_dir) -> Path:
    """``figures_dir`` as the report links it: relative to the report's folder, which
    holds ``figures/`` (``main`` writes the figures to ``<report folder>/figures/NAME``)."""
    figures_dir = Path(figures_dir)
    return figures_dir.relative_to(figures_dir.parent.parent)


def _drake_version():
    try:
        from importlib.metadata import version
        return version("drake")
    except Exception:  # noqa: BLE001
        return "unknown"
