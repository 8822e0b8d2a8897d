"""e2m2: the reproducible companion to "Cultivating Divergent Multi-Objective Expertise in
Multiagent Systems via Expert Ensembles" (E2M2), with the MOMA-AC baseline.

Layout, in the order data flows (a module imports only from those above it)::

    config, preferences, metrics, methods, io, runs   pure: no torch, no MuJoCo
    envs/       scenarios, robots as data, batched steppers, the analytic task
    eval/       preference sweeps of any policy
    learn/      replay, networks, learner, collector, checkpoint, loop, policy
    analysis/   statistics, report, plots, style          (never torch or MuJoCo)
    launch/     command line, the reproduction plan, notebook support
    bench/      throughput benchmarks

``eval`` sits upstream of ``learn`` because the training loop evaluates as it goes; a sweep
only needs a policy callable, never the learner.
"""

__version__ = "0.1.0"
