"""COXExplorationModule: cost-constrained optimistic exploration around a TanhNormal actor."""

from __future__ import annotations

from typing import Literal

import torch
from tensordict import TensorDict, TensorDictBase
from tensordict.nn import TensorDictModule, TensorDictModuleBase
from tensordict.utils import NestedKey
from torch import Tensor
from torchrl.envs.utils import ExplorationType, exploration_type
from torchrl.modules import ProbabilisticActor, TanhNormal

from coxq_torchrl import _compat
from coxq_torchrl.functional.bounds import cvar_tail_size
from coxq_torchrl.modules.critic_source import ExplorationCritics
from coxq_torchrl.modules.exploration_shift import ExplorationShift, ensemble_vjps
from coxq_torchrl.modules.squash import TanhSquash

__all__ = ["COXExplorationModule", "ExplorationMode"]

ExplorationMode = Literal["none", "optimistic", "cox"]
_MODES = ("none", "optimistic", "cox")
DIAGNOSTICS = ("eta", "cap_violated", "mgda_active", "shift_norm")


class COXExplorationModule(TensorDictModuleBase, ExplorationShift):
    r"""Shift a TanhNormal policy's pre-tanh mean towards optimistic, cost-safe actions.

    COX-Q's exploration (docs/ALGORITHM.md, "Exploration"; COX-Q Lemmas 1 and 2). At each
    collection step, with the policy ``u ~ N(μ_T(s), Σ_T)``, ``a = tanh(u)`` and the loss's
    *live* critics evaluated at ``a = tanh(μ_T)``:

    1. ``g_r = ∇_u Q_r^UB``, ``g_c = −∇_u Q_c^LB``, ``g_m = ∇_u Q_c^mean``;
    2. ``λ_in = λ + c·max(0, Q_c^CVaR − d)`` (``rectify="cap"``, the velocity form) or
       ``max(0, λ + c·(Q_c^CVaR − d))`` (``"alm"``, the actor's form: navigation, driving);
    3. ``v = g_r + λ_in g_c``, replaced by the Policy-MGDA projection onto
       ``{⟨g_r,u⟩_Σ ≥ 0, ⟨g_c,u⟩_Σ ≥ 0}`` when the cap is violated (``Q_cap ≥ d_cap``);
    4. ``η`` from Lemma 2: the largest minimiser of ``[η⟨g_m, v⟩_Σ − (d_cap − Q_cap)]_+`` on
       ``[0, δ/‖v‖_Σ]``;
    5. ``μ_E = μ_T + η Σ_T v`` and the action is sampled from ``tanh(N(μ_E, Σ_T))``.

    The cap value ``Q_cap`` is ``Q_c^CVaR`` (``cap_bound="cvar"``, default) or ``Q_c^mean``
    (``"mean"``, the navigation code), against ``d_cap = cap_limit`` (default: the loss's
    ``d``). The driving variant of the paper is ``mgda="always"`` (the projection of step 3
    for every state, not only over the cap) with ``rising_step="zero"`` (no shift whenever
    ``⟨g_m, v⟩_Σ > 0``, whatever the slack), and a fixed δ.

    The bounds' shape (``bounds_std``, ``reward_ub_spread``, ``reward_ub_fraction``,
    ``cost_lb_tail``, ``cost_lb_fraction``) select the per-family forms of
    :func:`~coxq_torchrl.functional.reward_upper_bound` and
    :func:`~coxq_torchrl.functional.cost_lower_bound`.

    ``mode="optimistic"`` is the ORAC-style variant: ``v = ∇_u[Q_r^UB − w·Q_c^LB]`` with the
    actor's penalty weight ``w = max(0, λ + c·(Q_c − d))``, where ``Q_c`` is the mean over the
    slots ``Q_c^LB`` uses (the CVaR tail by default; the lowest slots in the authors' ORAC
    ablation), full step ``δ/‖v‖_Σ``, no cap, no MGDA. ``mode="none"`` is the plain actor. The
    shift happens only under ``ExplorationType.RANDOM`` (what collectors use); under
    ``DETERMINISTIC`` the action is exactly ``tanh(μ_T)``.

    δ is read from ``delta_key`` (written by
    :class:`~coxq_torchrl.transforms.CostRecentBudget`) when the input has it, else the fixed
    ``delta``. ``delta_key`` is an optional entry of ``in_keys``, the way TorchRL's
    ``LSTMModule`` lists its recurrent states (read with a default when absent): ``in_keys``
    names everything the module reads, so what selects a policy's inputs by ``in_keys``
    (``CudaGraphModule``, whose captured graph copies in only those entries; a
    ``TensorDictSequential``) passes δ on; an input without it uses ``delta``. The critics, λ
    and ``d`` are the loss's own (no copies), so collection always sees the current critics;
    with ``register_critics=True`` weight sync carries them too (the loss is a submodule).

    **Device and dtype.** The actor is the loss's own actor, so the module and its loss live
    on one device and dtype: ``.to()`` (``.double()``, ``.cuda()``, ...) on this module
    converts the whole loss too (critics, λ, target networks), registered or not, rather than
    the actor alone, which would leave the loss half converted. ``parameters()`` and
    ``state_dict()`` stay the actor's unless ``register_critics=True``. A ``loss`` that is not
    an ``nn.Module`` (another object with the critic interface) is its owner's to convert.

    The written ``loc``/``scale`` are the *unshifted* ``μ_T``/``σ``, as the plain actor writes
    them, so the replay buffer never stores the shifted distribution; the shift
    is reported under ``("cox", ...)``: ``eta``, ``cap_violated``, ``mgda_active`` and
    ``shift_norm`` (``‖μ_E − μ_T‖_{Σ⁻¹} = η‖v‖_Σ ≤ δ``), each shaped ``(*batch, 1)``. What
    they mean depends on the mode:

    - ``"cox"``: ``eta`` is Lemma 2's step (step 4), ``cap_violated`` whether
      ``Q_cap ≥ d_cap`` (the cap of step 3), ``mgda_active`` whether Policy-MGDA changed ``v``,
      ``shift_norm`` the shift's length, anywhere in ``[0, δ]``.
    - ``"optimistic"``: ``eta`` is the full step ``δ/‖v‖_Σ`` (0 where ``v = 0``), so
      ``shift_norm`` is δ wherever ``v ≠ 0``; ``cap_violated`` whether the penalty's cost
      value ``Q_c`` (the mean over ``Q_c^LB``'s slots) is ``≥ d`` (where ``w ≥ λ``); a
      diagnostic only, as there is no cap; ``mgda_active`` is always ``False``.
    - ``"none"``, and every mode under ``ExplorationType.DETERMINISTIC``: no shift; ``eta``
      and ``shift_norm`` are 0, ``cap_violated`` and ``mgda_active`` are ``False`` (no critic is
      evaluated, so they say nothing about the constraint).

    Args:
        actor: a ``ProbabilisticActor`` whose distribution is ``TanhNormal`` over ``"loc"`` and
            ``"scale"`` (e.g. :func:`~coxq_torchrl.modules.make_tanh_normal_actor`); the same
            actor the loss trains.
        loss: the loss owning the critics and λ (``TQCCostLoss`` or a subclass), or any
            object with the :class:`~coxq_torchrl.modules.ExplorationCritics` interface.
            Where it also exposes its ensembles
            (:class:`~coxq_torchrl.modules.ExplorationCriticEnsembles`, as ``TQCCostLoss``
            does) and they are ReLU MLPs (:func:`~coxq_torchrl.modules.make_quantile_critic`),
            the bounds' gradients are computed by hand
            (:class:`~coxq_torchrl.kernels.EnsembleVJP`); otherwise by autograd through
            ``critic_quantiles``. ``coxq_torchrl.kernels.set_enabled(False)`` takes the
            autograd path for every module.

    Keyword Args:
        mode: ``"cox"`` (default), ``"optimistic"`` or ``"none"``.
        delta: the Mahalanobis radius δ when ``delta_key`` is absent (default 1.0, ``>= 0``).
        beta_r: optimism of ``Q_r^UB`` (default 4).
        beta_c: pessimism of ``Q_c^LB`` (default 3).
        penalty_coef: ``c`` in ``λ_in``; defaults to the loss's ``penalty_coef``.
        rectify: ``"cap"`` (default) or ``"alm"``: the form of ``λ_in`` (step 2).
        cap_bound: ``"cvar"`` (default) or ``"mean"``: the cost value of the cap and slack.
        cap_limit: ``d_cap``, ``>= 0``; defaults to the loss's ``q_cost_limit``.
        bounds_std: ``"population"`` (default) or ``"sample"`` ensemble std in the bounds.
        reward_ub_spread: ``"critic_means"`` (default) or ``"per_slot"`` (see
            :func:`~coxq_torchrl.functional.reward_upper_bound`).
        reward_ub_fraction: upper fraction of reward slots in ``Q_r^UB``, in ``(0, 1]``
            (default 1: all).
        cost_lb_tail: ``"upper"`` (default) or ``"lower"`` slots in ``Q_c^LB``.
        cost_lb_fraction: fraction of cost slots in ``Q_c^LB``, in ``(0, 1]``; defaults to the
            loss's ``cvar_fraction``.
        mgda: ``"violated"`` (default: Policy-MGDA only where ``Q_c^CVaR ≥ d``) or
            ``"always"`` (every state; the driving preset). Used by mode ``"cox"`` only, like
            the cap itself (so one preset serves the ablations too).
        rising_step: ``"lemma2"`` (default: Lemma 2's step) or ``"zero"`` (η = 0 wherever the
            first-order cost rises, ``⟨g_m, v⟩_Σ > 0``; the driving preset). Used by mode
            ``"cox"`` only.
        delta_key: where δ is read (default ``"cox_delta"``).
        diagnostics_key: sub-tensordict for the diagnostics (default ``"cox"``).
        register_critics: register ``loss`` as a submodule (default ``False``). By default the
            module only holds a reference to it: ``parameters()`` and ``state_dict()`` are the
            actor's alone (``actor.*``), so exporting the policy does not carry the critics,
            and ``.to()`` moves the actor only. TorchRL's weight sync sends what
            ``parameters()`` holds, so a multi-process collector needs ``True`` for its
            workers to see the updated critics and λ.
        compile: run steps 1-5 through ``torch.compile`` (default ``False``): one compiled
            graph per batch shape for the bounds' gradients, the direction and the step,
            with no host sync (Policy-MGDA is computed for every state and selected where
            the cap is violated). The first call runs eagerly (it fills cached constants),
            the second compiles (about 10-20 s on a CPU); later calls skip the Python and
            dispatch overhead of some hundred small operations, which dominates at the batch
            sizes of collection. The shift agrees with eager mode to float32 rounding, not
            bit for bit. Needs the library's ReLU-MLP critics (the hand-written gradients);
            no effect in mode ``"none"``, nor with the kernels switched off (then the shift
            runs eagerly through autograd). Dynamo's recompile limit (8 per function) counts
            every compiled policy of a process: beyond it, calls run eagerly, with its
            warning.

    Examples:
        Any object with the critic interface will do; here two linear "critics" of four
        quantiles per signal (``TQCCostLoss``'s docstring shows the module on the loss):

        >>> import torch
        >>> from tensordict import TensorDict
        >>> from torchrl.data import Bounded
        >>> from torchrl.envs.utils import ExplorationType, set_exploration_type
        >>> from coxq_torchrl.modules import make_tanh_normal_actor
        >>> class LinearCritics:
        ...     cvar_fraction, penalty_coef, num_quantiles, num_qvalue_nets = 0.5, 10.0, 4, 2
        ...     multiplier, q_cost_limit = torch.tensor(1.0), torch.tensor(0.2)
        ...     def critic_quantiles(self, tensordict, action=None, *, signal):
        ...         w = torch.tensor([1.0, -1.0] if signal == "reward" else [0.5, 0.5])
        ...         q = action @ w  # (*B,): critic 2 doubles it, the quantiles spread it
        ...         return torch.stack([q, 2 * q]).unsqueeze(-1) + torch.linspace(-0.1, 0.1, 4)
        >>> actor = make_tanh_normal_actor(3, Bounded(-1, 1, (2,)), num_cells=[16])
        >>> policy = COXExplorationModule(actor, LinearCritics(), mode="cox", delta=1.0)
        >>> td = TensorDict(observation=torch.randn(5, 3), batch_size=[5])
        >>> with set_exploration_type(ExplorationType.RANDOM), torch.no_grad():
        ...     out = policy(td)
        >>> out["action"].shape, bool((out["cox", "shift_norm"] <= 1.0 + 1e-5).all())
        (torch.Size([5, 2]), True)
    """


    def __init__(
        self,
        actor: ProbabilisticActor,
        loss: ExplorationCritics,
        *,
        mode: ExplorationMode = "cox",
        delta: float = 1.0,
        beta_r: float = 4.0,
        beta_c: float = 3.0,
        penalty_coef: float | None = None,
        mgda: Literal["violated", "always"] = "violated",
        rising_step: Literal["lemma2", "zero"] = "lemma2",
        rectify: Literal["cap", "alm"] = "cap",
        cap_bound: Literal["cvar", "mean"] = "cvar",
        cap_limit: float | None = None,
        bounds_std: Literal["population", "sample"] = "population",
        reward_ub_spread: Literal["critic_means", "per_slot"] = "critic_means",
        reward_ub_fraction: float = 1.0,
        cost_lb_tail: Literal["upper", "lower"] = "upper",
        cost_lb_fraction: float | None = None,
        delta_key: NestedKey = "cox_delta",
        diagnostics_key: str = "cox",
        register_critics: bool = False,
        compile: bool = False,
    ) -> None:
        super().__init__()
        if mode not in _MODES:
            raise ValueError(f"mode must be one of {_MODES}, got {mode!r}.")
        if not isinstance(loss, ExplorationCritics):
            # The interface's d was once called cost_limit, which also named the episodic D.
            renamed = (
                "; it has cost_limit, the old name: the interface reads q_cost_limit (d, the "
                "limit on the Q scale)"
                if hasattr(loss, "cost_limit") and not hasattr(loss, "q_cost_limit") else ""
            )
            raise TypeError(
                f"loss must be a TQCCostLoss or another object with the ExplorationCritics "
                f"interface (critic_quantiles, multiplier, q_cost_limit, cvar_fraction, "
                f"penalty_coef, num_quantiles, num_qvalue_nets), got {type(loss).__name__}"
                f"{renamed}."
            )
        if not (isinstance(delta, (int, float)) and delta >= 0):
            raise ValueError(f"delta must be a number >= 0, got {delta!r}.")
        for name, value in (("beta_r", beta_r), ("beta_c", beta_c)):
            if not (isinstance(value, (int, float)) and value >= 0):
                raise ValueError(f"{name} must be a number >= 0, got {value!r}.")
        if mgda not in ("violated", "always"):
            raise ValueError(f"mgda must be 'violated' or 'always', got {mgda!r}.")
        if rising_step not in ("lemma2", "zero"):
            raise ValueError(f"rising_step must be 'lemma2' or 'zero', got {rising_step!r}.")
        if penalty_coef is not None and not penalty_coef >= 0:
            raise ValueError(f"penalty_coef must be >= 0, got {penalty_coef!r}.")
        choices = {
            "rectify": (rectify, ("cap", "alm")),
            "cap_bound": (cap_bound, ("cvar", "mean")),
            "bounds_std": (bounds_std, ("population", "sample")),
            "reward_ub_spread": (reward_ub_spread, ("critic_means", "per_slot")),
            "cost_lb_tail": (cost_lb_tail, ("upper", "lower")),
        }
        for name, (value, allowed) in choices.items():
            if value not in allowed:
                raise ValueError(f"{name} must be one of {list(allowed)}, got {value!r}.")
        if cap_limit is not None and not (isinstance(cap_limit, (int, float)) and cap_limit >= 0):
            raise ValueError(f"cap_limit must be None or a number >= 0, got {cap_limit!r}.")
        if not isinstance(register_critics, bool):
            raise ValueError(f"register_critics must be a bool, got {register_critics!r}.")
        if not isinstance(compile, bool):
            raise ValueError(f"compile must be a bool, got {compile!r}.")
        if cost_lb_fraction is None:
            cost_lb_fraction = loss.cvar_fraction
        for name, value in (("reward_ub_fraction", reward_ub_fraction),
                            ("cost_lb_fraction", cost_lb_fraction)):
            if not (isinstance(value, (int, float)) and 0 < value <= 1):
                raise ValueError(f"{name} must be in (0, 1], got {value!r}.")
        if bounds_std == "sample" and loss.num_qvalue_nets < 2:
            raise ValueError(
                f"bounds_std='sample' needs at least 2 critics per signal, got "
                f"num_qvalue_nets={loss.num_qvalue_nets}."
            )
        if not {"loc", "scale"}.issubset(set(actor.in_keys) | set(actor.out_keys)):
            raise ValueError(
                "actor must be a ProbabilisticActor over 'loc' and 'scale' (a TanhNormal "
                f"policy); its keys are in={actor.in_keys}, out={actor.out_keys}."
            )
        prob_module = actor.module[-1]
        if getattr(prob_module, "distribution_class", None) is not TanhNormal:
            raise ValueError(
                "actor must sample from a TanhNormal (the shift acts on its pre-tanh mean), got "
                f"{getattr(prob_module, 'distribution_class', None)}."
            )
        kwargs = getattr(prob_module, "distribution_kwargs", {}) or {}
        self._squash = TanhSquash(kwargs.get("low", -1.0), kwargs.get("high", 1.0))
        self.actor = actor
        if register_critics:
            self.loss = loss
        else:
            # A plain reference, not a submodule: parameters()/state_dict() stay the actor's.
            self.__dict__["loss"] = loss
        self.register_critics = register_critics
        self.mode = mode
        self.delta = float(delta)
        self.beta_r = float(beta_r)
        self.beta_c = float(beta_c)
        self.penalty_coef = loss.penalty_coef if penalty_coef is None else float(penalty_coef)
        self.mgda = mgda
        self.rising_step = rising_step
        self.rectify = rectify
        self.cap_bound = cap_bound
        self.cap_limit = None if cap_limit is None else float(cap_limit)
        self.bounds_std = bounds_std
        self.reward_ub_spread = reward_ub_spread
        self.reward_ub_fraction = float(reward_ub_fraction)
        self.cost_lb_tail = cost_lb_tail
        self.cost_lb_fraction = float(cost_lb_fraction)
        cvar_tail_size(loss.num_quantiles, self.reward_ub_fraction)
        self._correction = 1 if bounds_std == "sample" else 0
        self.delta_key = delta_key
        self.diagnostics_key = diagnostics_key
        self.action_key = prob_module.out_keys[0]
        # The actor's own submodule, looked up once (not registered a second time).
        self.__dict__["_params_module"] = _loc_scale_module(actor)
        self._vjps = ensemble_vjps(loss)
        if compile and self._vjps is None:
            raise ValueError(
                "compile=True compiles the hand-written gradients of the library's critics: it "
                "needs a loss that exposes its ensembles (critic_ensembles(), as TQCCostLoss "
                "does with deactivate_vmap=False) over ReLU-MLP critics (make_quantile_critic); "
                "these critics go through autograd, so use compile=False."
            )
        # Not ``self.compile``: that is nn.Module.compile, which this must not shadow.
        self.compile_shift = compile
        self._cotangent_constants: dict = {}  # the bounds' per-column factors, per dtype
        self.__dict__["_compiled"] = None
        if compile and mode != "none":
            self._build_compiled()
        self.in_keys = [
            k for k in dict.fromkeys([*actor.in_keys, delta_key]) if k not in ("loc", "scale")
        ]
        self.out_keys = list(
            dict.fromkeys([*actor.out_keys, "loc", "scale"])
        ) + [(diagnostics_key, name) for name in DIAGNOSTICS]

    def _apply(self, fn, recurse: bool = True):
        # The actor's parameters are the loss's: converting them without the critics would
        # leave the loss half converted (and the shift mixing dtypes or devices). A registered
        # loss is converted as a submodule already.
        super()._apply(fn, recurse)
        if recurse and not self.register_critics and isinstance(self.loss, torch.nn.Module):
            _compat.apply_to_module(self.loss, fn)
        return self

    def _build_compiled(self) -> None:
        # Held outside the module's state (not pickled: each process compiles its own).
        # dynamic=False: one graph per batch shape, which a collector keeps fixed.
        self.__dict__["_compiled"] = torch.compile(
            self._hand_kernel, fullgraph=True, dynamic=False
        )

    def __getstate__(self) -> dict:
        state = super().__getstate__()
        state["_compiled"] = None
        return state

    def __setstate__(self, state: dict) -> None:
        super().__setstate__(state)
        if self.compile_shift and self.mode != "none":
            self._build_compiled()

    def _write_diagnostics(self, tensordict: TensorDictBase, **values: Tensor) -> None:
        sub = tensordict.get(self.diagnostics_key, None)
        if sub is None:  # one sub-TensorDict at once, not four nested writes
            tensordict.set(
                self.diagnostics_key,
                TensorDict({name: values[name] for name in DIAGNOSTICS},
                           batch_size=tensordict.batch_size, device=tensordict.device),
            )
            return
        for name in DIAGNOSTICS:
            sub.set(name, values[name])

    def _no_shift(self, tensordict: TensorDictBase) -> TensorDictBase:
        out = self.actor(tensordict)
        zeros = torch.zeros((*tensordict.batch_size, 1), device=out.get("loc").device)
        self._write_diagnostics(
            out,
            eta=zeros,
            cap_violated=zeros.bool(),
            mgda_active=zeros.bool(),
            shift_norm=zeros.clone(),
        )
        return out

    def _dist_params(self, tensordict: TensorDictBase) -> tuple[Tensor, Tensor]:
        """The actor's ``(loc, scale)``, written into ``tensordict`` as the actor writes them."""
        module = self._params_module
        if module is None:
            tensordict = self.actor.get_dist_params(tensordict)
            return tensordict.get("loc"), tensordict.get("scale")
        # The actor's own network on the tensors, without the TensorDict layers around it.
        loc, scale = module.module(*(tensordict.get(k) for k in module.in_keys))
        tensordict.set("loc", loc)
        tensordict.set("scale", scale)
        return loc, scale

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        if self.mode == "none" or exploration_type() != ExplorationType.RANDOM:
            return self._no_shift(tensordict)
        loc, scale = self._dist_params(tensordict)
        if loc.requires_grad or scale.requires_grad:  # collectors run under no_grad already
            loc, scale = loc.detach(), scale.detach()
        shifted, diagnostics = self._shift(tensordict, loc, scale)
        with torch.no_grad():
            # Sampling tanh(N(μ_E, Σ_T)) directly: the TanhNormal the actor would build
            # around μ_E, without rebuilding the distribution object every step.
            action = self._squash(shifted + scale * torch.randn_like(shifted))
        tensordict.set(self.action_key, action)
        self._write_diagnostics(tensordict, **diagnostics)
        return tensordict

    def shifted_loc(self, tensordict: TensorDictBase) -> tuple[Tensor, Tensor, Tensor]:
        """``(μ_T, μ_E, σ)`` for the input states, whatever the exploration type.

        The exploration mean the module would sample around (``μ_E = μ_T`` in mode
        ``"none"``); for analysis and tests. The input is not modified.
        """
        tensordict = tensordict.copy()
        loc, scale = self._dist_params(tensordict)
        loc, scale = loc.detach(), scale.detach()
        if self.mode == "none":
            return loc, loc.clone(), scale
        shifted, _ = self._shift(tensordict, loc, scale)
        return loc, shifted, scale


def _loc_scale_module(actor: ProbabilisticActor) -> TensorDictModule | None:
    """The actor's ``TensorDictModule`` writing ``loc``/``scale`` when it is the only module
    before the distribution (what ``make_tanh_normal_actor`` builds); else ``None``."""
    modules = list(actor.module)
    if len(modules) != 2 or type(modules[0]) is not TensorDictModule:
        return None
    module = modules[0]
    if list(module.out_keys) != ["loc", "scale"] or not isinstance(module.in_keys, list):
        return None
    return module
