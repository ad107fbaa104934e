"""Fine-tune: each experience trained on its own, nothing protects what came before (the
naive lower bound)."""

from nicag.cl import Strategy


class Finetune(Strategy):
    """Trains on the current experience only, with the template's loop and nothing else."""
