"""The wire protocol both processes share: the ``cuas.xml`` dialect and its one codec module."""
