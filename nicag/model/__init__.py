"""The grasp model: a conditional VAE, its configuration and checkpoints."""

from nicag.model.checkpoint import load_checkpoint, save_checkpoint
from nicag.model.collapse import CollapseReport, collapse_check
from nicag.model.config import MODEL_PRESETS, ModelConfig, make_model_config
from nicag.model.cvae import GraspCVAE, ModelOutput

__all__ = ["GraspCVAE", "ModelConfig", "ModelOutput", "MODEL_PRESETS", "make_model_config",
           "save_checkpoint", "load_checkpoint", "collapse_check", "CollapseReport"]
