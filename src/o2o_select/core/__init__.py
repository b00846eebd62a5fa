"""The decision core: knows nothing of torch or gymnasium."""
