# Placeholder: this folder's target comes with its issue (see its README.md).
