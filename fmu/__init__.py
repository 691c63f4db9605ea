from .importer import load  # external FMUs as co-simulation components (fmu/importer.py)
from .codegen import ExportError  # noqa: E402
from .export import export  # noqa: E402  standalone FMI 2.0/3.0 co-simulation FMUs (fmu/export.py)
