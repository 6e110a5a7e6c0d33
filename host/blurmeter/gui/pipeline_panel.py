"""Pipeline panel: the blur estimator, the preset and every option of the method.

The estimator chooser lists the registered estimators (``blurmeter.estimators``): the value
each frame shows with its unit, and the one a calibration model estimates from. The MAQ
pipeline below runs on every frame whatever is chosen (its overlay, and the crop every
estimator reads).

The tree is built from :class:`~blurmeter.pipeline.PipelineOptions` itself (fields,
allowed values, the numpydoc descriptions as tooltips), so a new option appears here
without touching the GUI. A change is validated by ``PipelineOptions`` and, when valid,
re-analyses the current frame; an invalid value is named in red and changes nothing.
"""

from __future__ import annotations

import dataclasses
import re

import pyqtgraph.parametertree as pt
from PySide6 import QtWidgets

from ..pipeline import OPTION_CHOICES, PRESETS, PipelineOptions, resolve_options
from ._widgets import EstimatorChooser

__all__ = ["PipelinePanel", "option_help", "plain_help"]

_INT_LIMITS = {"zscore_ddof": (0, 1), "prominence_ddof": (0, 1), "compare_decimals": (1, 15),
               "tie_seed": (0, 2**31 - 1)}
_FREE_TEXT = ("crop_center", "crop_size")


def option_help() -> dict[str, str]:
    """Option name -> its description from the ``PipelineOptions`` docstring."""
    doc = PipelineOptions.__doc__ or ""
    helps: dict[str, str] = {}
    names: list[str] = []
    for line in doc.splitlines():
        m = re.match(r"^    ([a-z_, ]+) : ", line)
        if m:
            names = [n.strip() for n in m.group(1).split(",")]
            for n in names:
                helps[n] = ""
        elif names and line.startswith("        "):
            for n in names:
                helps[n] = (helps[n] + " " + line.strip()).strip()
    return helps


_REF = r"(?:D\d+|§\d+(?:\.\d+)*)"
_LEAD_REFS = re.compile(rf"^((?:{_REF})(?:,\s*{_REF})*)\.\s+")
_PAREN_REFS = re.compile(rf"\s*\((?:spec\s+)?((?:spec\s+)?{_REF}(?:,\s*(?:spec\s+)?{_REF})*)\)")
_CODE_SEE = re.compile(r"\s*\(see ``_[^`]*``\)")


def plain_help(text: str) -> str:
    """A docstring description as an operator reads it in a tooltip: no reST markup (````"rig"````
    -> "rig"), no private code names, and the method's cross-references ("D5", "spec §1.2") said
    once at the end as where to read more (docs/method.md lists the deviations D1-D16)."""
    refs: list[str] = []

    def keep(found: str) -> None:
        for ref in re.split(r",\s*", found):
            ref = ref.replace("spec", "").strip()
            if ref and ref not in refs:
                refs.append(ref)

    text = _CODE_SEE.sub("", text)
    m = _LEAD_REFS.match(text)
    if m:
        keep(m.group(1))
        text = text[m.end():]
    text = _PAREN_REFS.sub(lambda m: keep(m.group(1)) or "", text)
    text = re.sub(r":\w+:`~?([^`]+)`", r"\1", text)  # :func:`x` -> x
    text = text.replace("``", "")
    text = re.sub(r"\s+([.,;])", r"\1", re.sub(r"\s{2,}", " ", text)).strip()
    if refs:
        devs = [r for r in refs if r.startswith("D")]
        secs = [r for r in refs if r.startswith("§")]
        where = ", ".join(([f"deviation {', '.join(devs)}"] if devs else [])
                          + ([f"method section {', '.join(s[1:] for s in secs)}"] if secs else []))
        text += f"{'' if text.endswith('.') else '.'} See docs/method.md ({where})."
    return text


def _text(value) -> str:
    if isinstance(value, tuple):
        return ",".join(f"{v:g}" if isinstance(v, float) else str(v) for v in value)
    return str(value)


def _parse_size(text: str):
    parts = [p.strip() for p in str(text).split(",")]
    try:
        nums = [int(p) for p in parts]
    except ValueError:
        raise ValueError(f"option 'crop_size' must be an integer or 'width,height'; got {text!r}") from None
    return nums[0] if len(nums) == 1 else tuple(nums)


class PipelinePanel(QtWidgets.QWidget):
    """Edits :attr:`AnalysisPresenter.options`."""

    def __init__(self, analysis, parent=None):
        super().__init__(parent)
        self.analysis = analysis
        self._syncing = False
        helps = option_help()
        children = [{"name": "preset", "title": "Preset", "type": "list", "limits": list(PRESETS),
                     "value": analysis.options.preset,
                     "tip": "Named configuration; the options below start from it"}]
        for f in dataclasses.fields(PipelineOptions):
            if f.name == "preset":
                continue
            value = getattr(analysis.options, f.name)
            spec = {"name": f.name, "title": f.name, "tip": plain_help(helps.get(f.name, ""))}
            if f.name in OPTION_CHOICES:
                spec.update(type="list", limits=list(OPTION_CHOICES[f.name]), value=value)
            elif isinstance(value, bool):
                spec.update(type="bool", value=value)
            elif f.name in _FREE_TEXT:
                spec.update(type="str", value=_text(value))
            elif f.name in _INT_LIMITS:
                spec.update(type="int", value=value, limits=_INT_LIMITS[f.name])
            else:
                spec.update(type="float", value=value, step=0.05 if value < 5 else 1.0, decimals=6)
            children.append(spec)
        self.params = pt.Parameter.create(name="pipeline", type="group", children=children)
        self.tree = pt.ParameterTree(showHeader=False)
        self.tree.setParameters(self.params, showTop=False)
        self.tree.header().setSectionResizeMode(0, QtWidgets.QHeaderView.ResizeToContents)
        # The description over the option's name and its value, not only over an open editor.
        for p in self.params.children():
            for item in p.items:
                for column in (0, 1):
                    item.setToolTip(column, p.opts.get("tip", ""))
        self.setMinimumWidth(300)
        self.params.sigTreeStateChanged.connect(self._changed)

        self.reset_button = QtWidgets.QPushButton("Reset to preset")
        self.reset_button.setToolTip("Set every option back to the selected preset's value")
        self.reset_button.clicked.connect(self.reset_to_preset)
        self.status = QtWidgets.QLabel()
        self.status.setWordWrap(True)

        self.estimator = EstimatorChooser(
            analysis, "Blur estimator: the value each frame shows, and the one a calibration model "
                      "turns into a speed (docs/estimators.md)")
        chooser = QtWidgets.QFormLayout()
        chooser.addRow("Estimator", self.estimator)

        lay = QtWidgets.QVBoxLayout(self)
        lay.addLayout(chooser)
        lay.addWidget(self.tree, 1)
        row = QtWidgets.QHBoxLayout()
        row.addWidget(self.reset_button)
        row.addStretch(1)
        lay.addLayout(row)
        lay.addWidget(self.status)
        analysis.options_changed.connect(self.show_options)
        self._describe(analysis.options)

    # -- tree <-> options ---------------------------------------------------------------
    def values(self) -> dict:
        """The tree's current values (free-text fields as typed)."""
        return {p.name(): p.value() for p in self.params.children()}

    def options_from_tree(self) -> PipelineOptions:
        """Validate the tree into options; raises ValueError naming the bad option."""
        values = self.values()
        preset = values.pop("preset")
        values["crop_size"] = _parse_size(values["crop_size"])
        return resolve_options(preset, **values)

    def _changed(self, *_):
        if self._syncing:
            return
        changed_preset = self.params.child("preset").value() != self.analysis.options.preset
        if changed_preset:
            # A new preset means "start from it": every option takes the preset's value.
            self.reset_to_preset()
            return
        try:
            options = self.options_from_tree()
        except ValueError as exc:
            self.status.setStyleSheet("color: #c00000")
            self.status.setText(f"Not applied: {exc}")
            return
        self.analysis.set_options(options)
        self._describe(options)

    def reset_to_preset(self) -> None:
        preset = self.params.child("preset").value()
        self.show_options(PRESETS[preset])
        self.analysis.set_options(PRESETS[preset])
        self._describe(PRESETS[preset])

    def show_options(self, options: PipelineOptions) -> None:
        """Show ``options`` in the tree without re-triggering an analysis."""
        self._syncing = True
        try:
            for p in self.params.children():
                value = getattr(options, p.name())
                p.setValue(_text(value) if p.name() in _FREE_TEXT else value)
        finally:
            self._syncing = False
        self._describe(options)

    def _describe(self, options: PipelineOptions) -> None:
        base = PRESETS.get(options.preset, PRESETS["reference"])
        changed = [f.name for f in dataclasses.fields(options)
                   if f.name != "preset" and getattr(options, f.name) != getattr(base, f.name)]
        self.status.setStyleSheet("")
        self.status.setText(f"Preset {options.preset}" + (
            f"; changed: {', '.join(changed)}" if changed else " (unchanged)"))
        for p in self.params.children():
            # Bold the options that differ from the preset, as a reminder they are deviations.
            item = next(iter(p.items), None) if p.items else None
            if item is not None:
                font = item.font(0)
                font.setBold(p.name() in changed)
                item.setFont(0, font)
