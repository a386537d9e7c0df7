"""The integrators of the stages with integral action at the hover equilibrium, for
:mod:`se3drake.studies.stability` (and the delay margin, which sets its equilibrium
there): the translational law's z* holding the thrust error of the controller's model
(:class:`~se3drake.blocks.control.integral_saturation.IntegralNestedSaturation`) and the
attitude tracker's zeta* holding a constant body torque
(:class:`~se3drake.blocks.control.attitude_integral.AttitudeIntegral`, the torque of a
``com_offset``), and the words the report's prediction gets for them.
"""

import numpy as np

from se3drake.scenarios.tracking import hover_torque_offset, model_offset


def set_integrals(scenario, loop, context, info):
    """Write z* and zeta* into ``context`` (a root context of ``loop.diagram``) for the
    stages that have integrators; add ``integral`` / ``attitude_integral`` to ``info``."""
    tr, tk = loop.translational, loop.tracker
    if getattr(tr, "num_integral", 0):
        z = np.asarray(tr.law.equilibrium_integral(model_offset(scenario)[1]), dtype=float)
        tr.set_integral(tr.GetMyContextFromRoot(context), z)
        info["integral"] = z
    if getattr(tk, "num_integral", 0):
        zt = tk.stabilizer.integral.equilibrium_integral(hover_torque_offset(scenario))
        tk.set_integral(tk.GetMyContextFromRoot(context), zt)
        info["attitude_integral"] = zt
    return info


def prediction_words(text, scenario):
    """The report's ``prediction`` sentence with the integrators' error dynamics."""
    if hasattr(scenario.translational, "linear_matrix"):
        text = text.replace("poles per axis (s^2 + k_d s + k_p)", (
            "error dynamics with the integrator per axis (s^3 + a (K2 + K1/K2) s^2 + a (K1 + "
            "K_I/K2) s + a K_I, a = rho sigma2'(z*); exact for an exact model only)"))
    if getattr(scenario.tracker, "integral", None) is not None:
        text = text.replace("J s^2 + K_Omega s + K", (
            "with the tracker's integral in (theta, theta', zeta~): J theta'' = -K theta - "
            "K_Omega theta' - S zeta~, zeta~' = KI (theta' + (c/k) K theta), S = "
            "diag(1 - (delta/MI)^2) at the held torque delta"))
    return text
