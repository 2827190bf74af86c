"""The infrastructure under training and the experiment: files written whole and locked
(`files`), worker processes (`processes`), Ray (`cluster`) and what made an output
(`provenance`)."""
