"""Placeholder: the moderngl renderer arrives with its own issue; it will export tier costs."""
