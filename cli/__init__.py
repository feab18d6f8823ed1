"""The top room: the ``objectworld`` command line, the demo and the process supervisor; the
only package that imports api, worker, sim and bench together."""
