"""e2m2: the reproducible companion to "Cultivating Divergent Multi-Objective Expertise in
Multiagent Systems via Expert Ensembles" (E2M2), with the MOMA-AC baseline.

Data flows one way through the package::

    envs -> replay -> networks -> algorithm -> evaluate -> metrics -> results -> train -> figures

(`train` sits after `results` because it writes result files; `figures` never imports torch.)
"""

__version__ = "0.1.0"
