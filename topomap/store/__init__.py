"""The SQLAlchemy store of sites, maps, recordings, labels and predictions."""
