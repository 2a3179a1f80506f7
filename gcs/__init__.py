"""Ground station: wire protocol, link, GCS application, console, viewer, trial store, the cuas command."""
