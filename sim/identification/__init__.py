"""Identification of a spec's physical parameters from a closed-loop record (`kappa identify`).

- `excitation`: a safe excitation designed from the spec (the board's periodic multi-sine
  reference, amplitude and frequency chosen from the spec's ranges) and the conservative law
  setting it runs under;
- `record`: the measured angle and applied torque on a uniform grid, cut into segments, with
  the checks that refuse bad data (too short, no excitation, saturated);
- `fit`: the simulation-error fit of chosen physical parameters with CasADi and ipopt, the
  covariance from the Jacobian, and the validation on held-out segments;
- `identifiability`: which parameters the data separates, and the combinations it identifies
  where it does not (the lever arm's masses and lengths enter only through two).

Pure simulation-side code (kappa.codegen only); the board session lives in kappa.host.identify.
"""

from kappa.sim.identification.record import IdentificationError, Record
from kappa.sim.identification.excitation import Excitation, design_excitation
from kappa.sim.identification.fit import FitResult, fit_parameters

__all__ = ["Excitation", "FitResult", "IdentificationError", "Record", "design_excitation", "fit_parameters"]
