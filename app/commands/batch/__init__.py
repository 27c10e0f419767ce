"""`shatterbox batch` (docs/batch.md): the batch file's keys and checks (spec.py), its runs (runs.py),
running them (runner.py) on an executor (executors.py: local processes; ray_executor.py: Ray tasks),
the table, contact sheet and report (report.py), the key docs (docs.py)."""
from app.commands.batch.spec import FORMATS, RecordSettings, BatchSection, RunSection, Setting, positive_int  # noqa: F401
from app.commands.batch.runs import Batch, BatchRun, batch_from_dict, load_batch  # noqa: F401
from app.commands.batch.runner import BatchResult, RunResult, batch_command, run_batch  # noqa: F401
from app.commands.batch.executors import EXECUTORS, ExecutorError, LocalExecutor  # noqa: F401
# last: the function `report` must shadow the submodule of the same name, which the imports above load
from app.commands.batch.report import TABLE_COLUMNS, report, table_rows, write_outputs  # noqa: F401
