<?xml version="1.0" encoding="UTF-8"?>
<!-- One lane each way. The main road has priority (2): the ego, on the side road, turns left
     across the eastbound stream into the westbound one. -->
<edges>
    <edge id="south-in" from="south" to="centre" numLanes="1" speed="13.89" priority="1"/>
    <edge id="south-out" from="centre" to="south" numLanes="1" speed="13.89" priority="1"/>
    <edge id="east-in" from="east" to="centre" numLanes="1" speed="13.89" priority="2"/>
    <edge id="east-out" from="centre" to="east" numLanes="1" speed="13.89" priority="2"/>
    <edge id="west-in" from="west" to="centre" numLanes="1" speed="13.89" priority="2"/>
    <edge id="west-out" from="centre" to="west" numLanes="1" speed="13.89" priority="2"/>
</edges>
