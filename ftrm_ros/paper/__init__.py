"""The paper's figures, corrected and as printed, regenerated from the model."""
