"""hullskel numerical pipeline: camera -> carve -> field -> critical -> streamlines -> rigid.

Never imports ``service``.
"""
