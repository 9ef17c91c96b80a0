"""Benchmark suite (``nnsos bench``, ``make bench``): scaling with network size, reductions on/off, build time.

* :mod:`~nnsos.bench.scaling` -- ReLU controllers of growing size on the paper's 2-state saturated plant,
  Algorithm 1 and the two-step method, with the fitted growth exponent of time against neuron count;
* :mod:`~nnsos.bench.reductions` -- each reduction of :mod:`nnsos.analysis.reductions` switched off in turn
  on the MPC-imitation network (PSD scalar counts, times, verdicts);
* :mod:`~nnsos.bench.build` -- the SOS build time of nnsos against SumOfSquares.py on the same program.

Every timing of one table is measured in the same run on the same machine, so their ratios compare.
"""
