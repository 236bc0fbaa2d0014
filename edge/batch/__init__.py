"""Batch work of the workstation side on Dask distributed: one engine from a laptop to a cluster.

The evaluation's stages, ``edge index add`` and ``edge vocab train`` hand
their independent tasks to an :class:`~edge.batch.engine.Engine`
(:func:`~edge.batch.engine.open_engine`):

- ``jobs == 1`` and no scheduler: the tasks run one after the other in this
  process (nothing is started; what a test or a small job wants);
- ``jobs > 1``: a Dask ``LocalCluster`` of ``jobs`` worker processes, one
  thread each, started with ``spawn`` (never ``fork``: see
  :mod:`edge.batch.threads`);
- ``scheduler="tcp://HOST:8786"`` (or ``EDGE_DASK_SCHEDULER``): the workers of
  an existing cluster, after :mod:`edge.batch.facts` has checked that every
  one runs this ``edge`` (version and code hash), has the libraries, sees the
  same model files and the shared cache folder.

Tasks are keyed by the content hash of what they produce (the evaluation's
cache paths), so two clients of one scheduler share a task in flight and a
rerun finds its results on disk.  Nothing on the device imports this
package; Dask is the ``batch`` extra (``pip install 'edge[batch]'``).
"""

from edge.batch.engine import SCHEDULER_VARIABLE, Engine, TaskCost, open_engine

__all__ = ["SCHEDULER_VARIABLE", "Engine", "TaskCost", "open_engine"]
