"""Server-rendered HTML pages (Jinja2) over the same services as the JSON API."""
