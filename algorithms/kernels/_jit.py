"""How the kernels are compiled: serial (the default) or threaded over particles and poses.

Serial kernels compile in a third of the time (numba's parallel lowering compiles every ``prange``
loop body again as a threaded ufunc) and spend less CPU per run: a suite already keeps every core
busy with one run per worker, and there threads only add their own overhead. A single long run on
a many-core machine finishes sooner threaded: set ``FASTSLAM_BENCH_PARALLEL=1`` before the first
import (its compiled kernels are cached apart). The results are the same either way: every
threaded loop writes one particle's (or pose's) own rows.

A kernel called from a ``fastmath`` kernel states ``fastmath`` itself: numba compiles a callee
that does not with its caller's flags and keeps that one machine code for the signature, in the
process and in the compile cache, so the simulator's ray casts would compute with fast math or not
depending on which kernel compiled first (tests/algorithms/test_fastmath_inheritance.py).

A kernel only other kernels call is compiled with ``INNER``: without the wrappers that let Python
(``no_cpython_wrapper``) or C (``no_cfunc_wrapper``) call it. numba otherwise builds and
optimises a wrapper that unboxes every argument, for every kernel, and the matcher's climb takes
31 of them. The kernel's own machine code is the same; only a first run compiles less
(docs/reproducibility.md, "The compile cache"). A test that calls one goes through a kernel of its
own (tests/algorithms/kernel_calls.py).
"""
import os

INNER = {"no_cpython_wrapper": True, "no_cfunc_wrapper": True}

PARALLEL = os.environ.get("FASTSLAM_BENCH_PARALLEL", "").strip().lower() in ("1", "true", "yes", "on")
