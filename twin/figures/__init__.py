"""Figures (PNG, matplotlib): the only package that imports matplotlib.

What it is: ``deactuation`` (figures 7 and 8: responses and angle histograms) and ``trajectory``
(figure 9: the tip path). Each function takes run records and a path and writes one PNG.

May import: numpy, matplotlib, ``twin.plant`` and ``twin.experiments`` (run records, metrics).
Never ``twin.cli`` or ``twin.viz``.
"""
