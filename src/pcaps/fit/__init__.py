"""``pcaps fit``: a cell's moduli and viscosities from its observed motion in the sound field.

The inverse problem of the forward model ``pcaps run``: weighted nonlinear least squares
in log-parameters over forward runs executed in parallel, with standard errors, 95 %
intervals, correlations and an honest "not identifiable" where the data do not decide,
and an experiment designer.

* :mod:`pcaps.fit.observations` -- the observation file (rows of experiments);
* :mod:`pcaps.fit.parameters` -- ``--free KEY[=LO:HI]``;
* :mod:`pcaps.fit.problem` -- the checked definition and the residuals;
* :mod:`pcaps.fit.forward` -- the forward runs (cached, resumable, ``-j N``);
* :mod:`pcaps.fit.estimate` -- the estimator (trust-region Gauss-Newton, covariance,
  identifiability);
* :mod:`pcaps.fit.driver` -- :func:`run_fit`, from start to report;
* :mod:`pcaps.fit.report`, :mod:`pcaps.fit.plots` -- ``fit.json``, ``fit.md``, figures;
* :mod:`pcaps.fit.design` -- ``pcaps fit --design``.

Not collective: the fit runs no MPI itself; each forward run is a serial process.
"""
