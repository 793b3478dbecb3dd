"""The demo and the sample pictures: not part of the add-on's runtime."""
