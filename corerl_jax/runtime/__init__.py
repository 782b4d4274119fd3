"""How a sweep's programs are kept, keyed and resumed, and the host they run on: the
program cache and its key (:mod:`.program_cache`, :mod:`.fingerprint`), XLA's compile
cache (:mod:`.compile_cache`), checkpoints (:mod:`.checkpoint`), atomic writes
(:mod:`.atomic`), host devices (:mod:`.hostdevices`), :mod:`.version`, :mod:`.cpu_lowering`.

Machinery on pytrees, arrays, files and code objects: it knows no learner, env, prior or
output format and imports nothing of corerl_jax outside this package. Importing the
package imports none of its modules (``hostdevices`` must run before jax is imported).
"""
