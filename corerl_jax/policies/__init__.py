"""A sweep's trained policies, exported with everything needed to act without the sweep.

Every finished sweep writes ``policies.msgpack`` and ``policies.json``
(:mod:`corerl_jax.sweep.export`); ``corerl_jax.load(out).policy(variant, seed)`` rebuilds
one run as a jitted deterministic CORE-RL policy (:mod:`.load`), the step the sweep's
evaluation takes (:mod:`.step`).
"""

from corerl_jax.policies.load import Export, Policy, read_meta
from corerl_jax.sweep.export import POLICIES_FILE, POLICIES_META

__all__ = ["POLICIES_FILE", "POLICIES_META", "Export", "Policy", "read_meta"]
