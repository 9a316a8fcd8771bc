"""One module per `pamcosim` verb; each adds its own subparser."""
