"""Phase 1 learners: Hedge, MWAL (thesis Algorithm 2), LPAL, projection, behaviour cloning."""

from .hedge import hedge_beta_from_eta, hedge_regret_bound, hedge_update, thesis_beta

__all__ = ["hedge_beta_from_eta", "hedge_regret_bound", "hedge_update", "thesis_beta"]
