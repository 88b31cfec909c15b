"""Per-substep passes of the numpy backend: forces that are not ``K u`` (contact, bulk viscosity).

The stepping kernel of :mod:`icrit.adapters.numpy_backend` computes, in one
pass over the cells, ``u_{n+1}``, ``v_{n+½}`` and ``a_{n+1} = M⁻¹(f_ext − K u_{n+1})``.
A :class:`SubstepPass` runs after that pass and adds its own force ``g`` to the
accelerations, ``a_{n+1} += M⁻¹ g_{n+1}``, before the next substep uses them:
kinematic contact (a force that stops the predicted interpenetration) and
artificial bulk viscosity (a pressure from the volumetric strain rate at
``v_{n+½}``) both fit this form, and neither needs a second force evaluation.

A pass that changes ``a`` must keep the backend's energy bookkeeping exact:

* the leapfrog kinetic energy of the substep, ``½ Σ m v_{n+½} (v_{n+½} + Δt a_{n+1})``,
  is in ``backend._acc[0]``: add ``½ Σ m v_{n+½} Δt Δa`` over the changed dofs;
* the work of its forces over the substep (trapezoidal, ``½ (g_n + g_{n+1})·(u_{n+1} − u_n)``,
  the form the kernel uses for the loads) goes to :attr:`SubstepPass.dissipated` with
  the opposite sign (a contact or a viscosity only takes energy out), so that
  ``kinetic + strain + released + dissipated = external + initial`` still holds;
* at loaded and prescribed dofs the kernel books ``½ (m a_n + f_int,n)·Δu`` as external
  work, and ``m a_n`` already holds the pass's force of the previous state: take that
  half back out of ``_acc[2]`` (the contact and viscosity passes show how).

With passes, :meth:`NumpyBackend.advance` runs the kernel one substep at a time
(the pass must see every substep); without any, the kernel takes up to
65536 substeps per call as before.
"""

from __future__ import annotations

import abc


class SubstepPass(abc.ABC):
    """A force applied after each kernel pass of the numpy backend.

    Parameters
    ----------
    backend : icrit.adapters.numpy_backend.NumpyBackend
        The backend whose state (``_u``, ``_v``, ``_a``, ``_mass``, ``_inv_mass``,
        ``_code``, ``_site_of_node``, ``_alive``, ``_dt``, ``_acc``) the pass reads and
        whose accelerations it changes.
    """

    def __init__(self, backend):
        self.backend = backend
        #: Energy this pass has taken out of the mesh since t = 0, in J (>= 0).
        self.dissipated = 0.0

    def reset(self) -> None:
        """Forget all history (called by ``start()`` before the initial evaluation)."""
        self.dissipated = 0.0

    def dt_factor(self) -> float:
        """Factor (<= 1) by which this pass lowers the stability limit of the elastic mesh."""
        return 1.0

    @abc.abstractmethod
    def apply(self, advanced: bool) -> None:
        """Add this pass's force to ``backend._a`` at the current state.

        ``advanced`` is True after a substep (book the work of the substep) and False
        after a re-evaluation of the same state (start, topology change, restore):
        then replace the force of the current state without booking work.
        """

    def rebuild(self) -> None:
        """The node→site map, the alive cells or the constraints changed."""

    def state(self):
        """What :meth:`set_state` needs to return to this instant (for checkpoints)."""
        return self.dissipated

    def set_state(self, state) -> None:
        self.dissipated = state
