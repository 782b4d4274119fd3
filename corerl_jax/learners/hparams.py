"""Building a learner's ``HParams`` (the traced hyperparameters) from Python numbers."""

from __future__ import annotations

import dataclasses


def hparam_names(cls) -> tuple[str, ...]:
    """Field names of a learner's ``HParams`` dataclass, in declaration order."""
    return tuple(f.name for f in dataclasses.fields(cls))


def build_hparams(cls, **values: float):
    """``cls`` (a learner's ``HParams``) from Python numbers as scalar leaves (float32, or
    bool for the flags of ``mixing.BOOL_FIELDS``).

    Every field is required except the floors of ``mixing.OPTIONAL_FIELDS`` (off when
    left out): a missing or unknown name raises ``ValueError`` naming it.
    """
    import jax.numpy as jnp

    from corerl_jax.mixing import BOOL_FIELDS, OPTIONAL_FIELDS

    values = {**{k: v for k, v in OPTIONAL_FIELDS.items() if k in hparam_names(cls)}, **values}

    names = hparam_names(cls)
    missing = sorted(set(names) - set(values))
    unknown = sorted(set(values) - set(names))
    if missing or unknown:
        raise ValueError(f"{cls.__module__}.{cls.__name__}: missing {missing},"
                         f" unknown {unknown}")
    return cls(**{k: jnp.asarray(v, bool if k in BOOL_FIELDS else jnp.float32)
                  for k, v in values.items()})
