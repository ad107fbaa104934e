"""The named moments of the strategy template, in the order they fire.

    before_training
      for each experience:  before_experience
                              for each epoch:  before_epoch
                                                 for each minibatch:  before_minibatch
                                                                      before_backward
                                                                      after_update
                                                                      after_minibatch
                                               after_epoch
                            after_experience
                            before_evaluation, after_evaluation   (when the loop evaluates)
    after_training

A strategy overrides the methods of these names; a plugin object (a metric logger, a
profiler) defines any of them and is added with `Strategy.add_plugin`. A method or a
callback whose name looks like one of these but is not (`before_bakward`) is refused:
a typo must not be silence.
"""

from __future__ import annotations

from nicag.errors import InputError

CALLBACKS = (
    "before_training",
    "before_experience",
    "before_epoch",
    "before_minibatch",
    "before_backward",
    "after_update",
    "after_minibatch",
    "after_epoch",
    "after_experience",
    "before_evaluation",
    "after_evaluation",
    "after_training",
)


class CallbackError(InputError):
    """A callback name that the template does not fire."""


def check_callback_name(name: str, owner: str = "callback") -> str:
    """`name` if the template fires it; CallbackError naming the known ones otherwise."""
    if name not in CALLBACKS:
        import difflib

        close = difflib.get_close_matches(name, CALLBACKS, n=1)
        hint = f"; did you mean {close[0]}?" if close else ""
        raise CallbackError(f"{owner} {name!r} is not a callback of the strategy template{hint} "
                            f"(callbacks: {', '.join(CALLBACKS)})")
    return name


def callback_like_names(obj) -> list[str]:
    """Attribute names of `obj` (an instance or a class) that look like callbacks."""
    return sorted(n for n in dir(obj) if n.startswith(("before_", "after_")) and callable(getattr(obj, n, None)))
