"""Exceptions raised by nicag. Each names the item that is wrong."""

from __future__ import annotations


class NicagError(Exception):
    """Base class: the CLI prints these without a traceback."""


class InputError(NicagError, ValueError):
    """An argument has the wrong shape, dtype, length or non-finite values."""


class URDFError(NicagError):
    """A URDF file is missing, does not parse, or cannot describe a hand."""


class HandSpecError(NicagError, ValueError):
    """A hand specification is inconsistent with itself or with its URDF."""


class PluginError(NicagError):
    """A plugin could not be found, loaded or validated."""


class UnknownPluginError(PluginError, KeyError):
    """No plugin of that name is registered in the group."""

    def __str__(self) -> str:  # KeyError would quote the message
        return str(self.args[0]) if self.args else ""


class DuplicatePluginError(PluginError):
    """Two plugins claim the same name in one group."""


class ObjectError(InputError):
    """A mesh cannot be a grasp object (not watertight, no volume, non-finite vertices),
    or an object or object set of that name does not exist."""


class CheckpointError(NicagError):
    """A checkpoint is missing, corrupt, or belongs to another hand."""


class JobError(NicagError):
    """A folder holds the output of another job (other inputs, options or command), or of
    no nicag job at all."""


class WorkerLostError(NicagError):
    """A task's worker process died (killed, out of memory) more often than it is retried."""


class FolderInUseError(JobError):
    """Another process holds the folder a job would write (nicag.folder_lock); `holder` is
    what it recorded of itself (pid, host, command, started), None when it wrote nothing."""

    def __init__(self, message: str, holder: dict | None = None):
        super().__init__(message)
        self.holder = holder
