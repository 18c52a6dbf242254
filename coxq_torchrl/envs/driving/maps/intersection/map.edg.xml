<?xml version="1.0" encoding="UTF-8"?>
<!-- One lane each way on every arm. The east-west road has priority (2): the ego, coming from
     the south, turns left across both east-west streams and the oncoming north-south one. -->
<edges>
    <edge id="south-in" from="south" to="centre" numLanes="1" speed="13.89" priority="1"/>
    <edge id="south-out" from="centre" to="south" numLanes="1" speed="13.89" priority="1"/>
    <edge id="north-in" from="north" to="centre" numLanes="1" speed="13.89" priority="1"/>
    <edge id="north-out" from="centre" to="north" numLanes="1" speed="13.89" priority="1"/>
    <edge id="east-in" from="east" to="centre" numLanes="1" speed="13.89" priority="2"/>
    <edge id="east-out" from="centre" to="east" numLanes="1" speed="13.89" priority="2"/>
    <edge id="west-in" from="west" to="centre" numLanes="1" speed="13.89" priority="2"/>
    <edge id="west-out" from="centre" to="west" numLanes="1" speed="13.89" priority="2"/>
</edges>
