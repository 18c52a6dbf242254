<?xml version="1.0" encoding="UTF-8"?>
<!-- Two-lane one-way straight road, 300 m, west to east (coxq-torchrl driving scenario). -->
<nodes>
    <node id="west" x="0.0" y="0.0" type="priority"/>
    <node id="east" x="300.0" y="0.0" type="priority"/>
</nodes>
