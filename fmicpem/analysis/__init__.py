"""The fidelity analysis of a study (thesis Steps 1-4): design, parallel co-simulations, surrogates, verdicts.

``FidelityAnalysis(study_path, out).run()`` -> :class:`AnalysisResult`; ``fmicpem fidelity`` is its CLI.
"""

from fmicpem.analysis.fidelity_analysis import AnalysisResult, FidelityAnalysis, load_surrogates

__all__ = ["AnalysisResult", "FidelityAnalysis", "load_surrogates"]
