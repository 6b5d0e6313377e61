"""Test-session guards for MPI runs.

* Under ``mpirun -n N`` (N > 1) the session must be started with ``--with-mpi``: pytest-mpi
  otherwise skips every MPI test and exits 0, which would hide a broken parallel path.
* A failure on one rank aborts the whole job (``MPI.COMM_WORLD.Abort``) after printing the
  report, instead of leaving the other ranks waiting in a collective until CI times out.
* pytest-mpi's closing "MPI Information" section (on every rank: the MPI library's whole build
  configuration, MPICH's ``MPICH CC: ...`` lines, and mpi4py's settings) is replaced by one
  line from rank 0.
"""

import sys

import pytest
from mpi4py import MPI


def pytest_configure(config):
    config.addinivalue_line("markers", "mpi4: the 4-rank (2x2 pencil) check, run by make test-mpi4")
    if MPI.COMM_WORLD.Get_size() > 1 and not config.getoption("--with-mpi", default=False):
        raise pytest.UsageError("running on %d ranks without --with-mpi would skip every MPI test"
                                % MPI.COMM_WORLD.Get_size())


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_makereport(item, call):
    outcome = yield
    report = outcome.get_result()
    comm = MPI.COMM_WORLD
    if report.failed and comm.Get_size() > 1:
        sys.stderr.write("\n[rank %d] FAILED %s (%s)\n%s\n[rank %d] aborting the MPI job\n"
                         % (comm.Get_rank(), item.nodeid, report.when, report.longreprtext,
                            comm.Get_rank()))
        sys.stderr.flush()
        comm.Abort(1)


_MPI_TESTS_PASSED = []


def pytest_runtest_logreport(report):
    if report.when == "call" and report.passed and "mpi" in report.keywords:
        _MPI_TESTS_PASSED.append(report.nodeid)


def pytest_sessionfinish(session, exitstatus):
    comm = MPI.COMM_WORLD
    if comm.Get_size() > 1 and not _MPI_TESTS_PASSED:
        if comm.Get_rank() == 0:
            sys.stderr.write("\nno MPI test ran on %d ranks: failing the session\n" % comm.Get_size())
        session.exitstatus = 1


@pytest.hookimpl(tryfirst=True)
def pytest_terminal_summary(terminalreporter, exitstatus, config):
    for plugin in config.pluginmanager.get_plugins():
        if type(plugin).__name__ == "MPIPlugin" and hasattr(plugin, "_is_testing_mpi"):
            if plugin._is_testing_mpi and MPI.COMM_WORLD.Get_rank() == 0:
                vendor, version = MPI.get_vendor()
                terminalreporter.write_line(
                    "MPI: %s %s, %d rank(s)" % (vendor, ".".join(map(str, version)),
                                                MPI.COMM_WORLD.Get_size()))
            plugin._is_testing_mpi = False      # its summary prints only under this flag
