"""Post-flight analysis of run logs: the thesis's tables, spectra, hypothesis tests and figures.

``cosim report RUN...`` (:func:`cosim.analysis.report.write_report`) and ``cosim compare A B``
(:func:`cosim.analysis.compare.write_compare`); the statistics and spectra are pure functions in
:mod:`cosim.analysis.stats` and :mod:`cosim.analysis.spectra`.
"""
