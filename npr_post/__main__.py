from npr_post.cli import entry

entry()
