"""Writes ``system.ssd`` next to this file: the coupled linear oscillators of thesis Sec. 3.3 (Fig. 3.5).

Sigma_1 (numerical) and Sigma_2 (physical) are Oscillator FMUs with m = 1 kg, k = 1 N/m and c = 1 % of
2 sqrt(k m) = 0.02 N.s/m. The force at the left end of Sigma_2 reaches the mass of Sigma_1 through the chain
"sensor" (gain alpha_s, then delay tau_s); the velocity of Sigma_1 drives the left end of Sigma_2 through the
chain "actuator" (gain alpha_a, then delay tau_a). Both chains are written artefact-free (gain 1, delay 0):
the study's theta sets them. Bond "interface": effort f_left -> F, flow v -> v_left. Convergence thresholds
epsilon_12 [N] = epsilon_21 [m/s] = 2.22e-15 (Sec. 3.3.2). Run: ``python models/oscillator/make_system.py``.
"""

from pathlib import Path

from fmicpem.artefacts import ArtefactSpec
from fmicpem.system import Component, System, write_ssd

FMU = "../../fmus/build/Oscillator.fmu"  # relative to this folder; built by fmicpem.fmu.build_all()
SENSOR = "Sigma2.f_left->Sigma1.F"
ACTUATOR = "Sigma1.v->Sigma2.v_left"


def oscillator_system() -> System:
    """The substructured system with identity artefact chains."""
    params = {"m": 1.0, "k": 1.0, "c": 0.02}
    system = System("coupled_oscillators", [Component("Sigma1", FMU, dict(params)),
                                            Component("Sigma2", FMU, dict(params))], abs_tol=2.22e-15, rel_tol=0.0)
    system.connect("Sigma2.f_left", "Sigma1.F")
    system.connect("Sigma1.v", "Sigma2.v_left")
    for name, connection in (("sensor", SENSOR), ("actuator", ACTUATOR)):
        system.add_chain(name, [connection], [ArtefactSpec("gain", {"factor": 1.0}),
                                              ArtefactSpec("delay", {"duration": 0.0})])
    system.add_bond("interface", effort=[SENSOR], flow=[ACTUATOR])
    return system


if __name__ == "__main__":
    write_ssd(oscillator_system(), Path(__file__).with_name("system.ssd"))
