"""How a sweep's programs are kept, keyed and resumed, and the host they run on.

* :mod:`.program_cache` and :mod:`.fingerprint`: compiled programs kept on disk, keyed
  by the content of everything tracing read (the user's own code included);
* :mod:`.compile_cache`: XLA's persistent compilation cache, scoped to a call;
* :mod:`.checkpoint`: the learner state and the results so far, digested on disk;
* :mod:`.atomic`: file writes a reader never sees half done;
* :mod:`.hostdevices`: one XLA CPU device per core, set before jax starts;
* :mod:`.version`: the package's version (the program key, meta.json, ``--version``);
* :mod:`.cpu_lowering`: the stable name of the XLA:CPU lowering the benchmarks compare.

Machinery on pytrees, arrays, files and code objects: it knows no learner, env, prior or
output format, and imports nothing of corerl_jax outside this package (the learners,
the sweep and the outputs call it). Importing this package imports none of its modules
(``hostdevices`` must run before jax is imported).
"""
