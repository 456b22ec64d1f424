"""The stable import path of the local launcher: :class:`LocalStack` lives in
:mod:`service.stack.launch`."""

from service.stack.launch import LocalStack, StackFailedError, free_port

__all__ = ["LocalStack", "StackFailedError", "free_port"]
