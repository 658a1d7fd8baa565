"""Fidelity studies: a study file (TOML) names a system, its artefact parameters theta with their
distributions, the excitation, the QoIs and indicators, the admissible fidelity and the numerical settings.

``load_study(path).evaluate(theta)`` returns every indicator for one theta; the format is documented in
:mod:`fmicpem.study.loader` and ``docs/study-file.md``.
"""

from fmicpem.study.distributions import Distribution, joint_distribution
from fmicpem.study.excitation import Excitation, ExcitationSum, make_excitation, parse_excitation
from fmicpem.study.fields import StudyError
from fmicpem.study.loader import load_study
from fmicpem.study.study import Study
from fmicpem.study.theta import ThetaParameter

__all__ = ["Distribution", "Excitation", "ExcitationSum", "Study", "StudyError", "ThetaParameter",
           "joint_distribution", "load_study", "make_excitation", "parse_excitation"]
