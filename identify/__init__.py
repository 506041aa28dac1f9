"""Output-only modal identification (streaming covariance SSI), uncertainty, free decay/ERA."""
