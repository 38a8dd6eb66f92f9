<?xml version="1.0" encoding="UTF-8"?>

<!-- generated on 2026-12-16T11:04:56.909764+00:00 by Eclipse SUMO netconvert 1.28.0
<netconvertConfiguration xmlns:xsi="http://www.w3.org/2001/XMLSchema-instance" xsi:noNamespaceSchemaLocation="http://sumo.dlr.de/xsd/netconvertConfiguration.xsd">

    <input>
        <node-files value="src/lanegame/scenarios/sumo/five_lane.nod.xml"/>
        <edge-files value="src/lanegame/scenarios/sumo/five_lane.edg.xml"/>
    </input>

    <output>
        <output-file value="src/lanegame/scenarios/sumo/five_lane.net.xml"/>
    </output>

    <processing>
        <offset.disable-normalization value="true"/>
    </processing>

    <junctions>
        <no-internal-links value="true"/>
        <no-turnarounds value="true"/>
    </junctions>

</netconvertConfiguration>
-->

<net version="1.20" junctionCornerDetail="5" limitTurnSpeed="5.50" xmlns:xsi="http://www.w3.org/2001/XMLSchema-instance" xsi:noNamespaceSchemaLocation="http://sumo.dlr.de/xsd/net_file.xsd">

    <location netOffset="0.00,0.00" convBoundary="0.00,0.00,600.00,0.00" origBoundary="0.00,0.00,600.00,0.00" projParameter="!"/>

    <edge id="approach" from="n0" to="n1" priority="-1">
        <lane id="approach_0" index="0" speed="35.00" length="90.00" shape="0.00,-14.40 90.00,-14.40">
            <param key="terrain" value="-1"/>
        </lane>
        <lane id="approach_1" index="1" speed="35.00" length="90.00" shape="0.00,-11.20 90.00,-11.20">
            <param key="terrain" value="0.5"/>
        </lane>
        <lane id="approach_2" index="2" speed="35.00" length="90.00" shape="0.00,-8.00 90.00,-8.00">
            <param key="terrain" value="0.5"/>
        </lane>
        <lane id="approach_3" index="3" speed="35.00" length="90.00" shape="0.00,-4.80 90.00,-4.80">
            <param key="terrain" value="0.5"/>
        </lane>
        <lane id="approach_4" index="4" speed="35.00" length="90.00" shape="0.00,-1.60 90.00,-1.60">
            <param key="terrain" value="-1"/>
        </lane>
        <param key="region_length" value="5"/>
    </edge>
    <edge id="bend" from="n1" to="n2" priority="-1">
        <lane id="bend_0" index="0" speed="35.00" length="120.00" shape="90.00,-14.40 210.00,-14.40">
            <param key="terrain" value="-1"/>
        </lane>
        <lane id="bend_1" index="1" speed="35.00" length="120.00" shape="90.00,-11.20 210.00,-11.20">
            <param key="terrain" value="-1"/>
        </lane>
        <lane id="bend_2" index="2" speed="35.00" length="120.00" shape="90.00,-8.00 210.00,-8.00">
            <param key="terrain" value="0.5"/>
        </lane>
        <lane id="bend_3" index="3" speed="35.00" length="120.00" shape="90.00,-4.80 210.00,-4.80">
            <param key="terrain" value="0.5"/>
        </lane>
        <lane id="bend_4" index="4" speed="35.00" length="120.00" shape="90.00,-1.60 210.00,-1.60">
            <param key="terrain" value="0.5"/>
        </lane>
        <param key="region_length" value="5"/>
    </edge>
    <edge id="exit" from="n3" to="n4" priority="-1">
        <lane id="exit_0" index="0" speed="35.00" length="210.00" shape="390.00,-14.40 600.00,-14.40">
            <param key="terrain" value="-1"/>
        </lane>
        <lane id="exit_1" index="1" speed="35.00" length="210.00" shape="390.00,-11.20 600.00,-11.20">
            <param key="terrain" value="0.5"/>
        </lane>
        <lane id="exit_2" index="2" speed="35.00" length="210.00" shape="390.00,-8.00 600.00,-8.00">
            <param key="terrain" value="0.5"/>
        </lane>
        <lane id="exit_3" index="3" speed="35.00" length="210.00" shape="390.00,-4.80 600.00,-4.80">
            <param key="terrain" value="0.5"/>
        </lane>
        <lane id="exit_4" index="4" speed="35.00" length="210.00" shape="390.00,-1.60 600.00,-1.60">
            <param key="terrain" value="-1"/>
        </lane>
        <param key="region_length" value="5"/>
    </edge>
    <edge id="works" from="n2" to="n3" priority="-1">
        <lane id="works_0" index="0" speed="35.00" length="180.00" shape="210.00,-14.40 390.00,-14.40">
            <param key="terrain" value="0.5"/>
        </lane>
        <lane id="works_1" index="1" speed="35.00" length="180.00" shape="210.00,-11.20 390.00,-11.20">
            <param key="terrain" value="0.5"/>
        </lane>
        <lane id="works_2" index="2" speed="35.00" length="180.00" shape="210.00,-8.00 390.00,-8.00">
            <param key="terrain" value="0.5"/>
        </lane>
        <lane id="works_3" index="3" speed="35.00" length="180.00" shape="210.00,-4.80 390.00,-4.80">
            <param key="terrain" value="-1"/>
        </lane>
        <lane id="works_4" index="4" speed="35.00" length="180.00" shape="210.00,-1.60 390.00,-1.60">
            <param key="terrain" value="-1"/>
        </lane>
        <param key="region_length" value="5"/>
    </edge>

    <junction id="n0" type="dead_end" x="0.00" y="0.00" incLanes="" intLanes="" shape="0.00,0.00 0.00,-16.00"/>
    <junction id="n1" type="priority" x="90.00" y="0.00" incLanes="approach_0 approach_1 approach_2 approach_3 approach_4" intLanes="" shape="90.00,0.00 90.00,-16.00 90.00,0.00">
        <request index="0" response="00000" foes="00000"/>
        <request index="1" response="00000" foes="00000"/>
        <request index="2" response="00000" foes="00000"/>
        <request index="3" response="00000" foes="00000"/>
        <request index="4" response="00000" foes="00000"/>
    </junction>
    <junction id="n2" type="priority" x="210.00" y="0.00" incLanes="bend_0 bend_1 bend_2 bend_3 bend_4" intLanes="" shape="210.00,0.00 210.00,-16.00 210.00,0.00">
        <request index="0" response="00000" foes="00000"/>
        <request index="1" response="00000" foes="00000"/>
        <request index="2" response="00000" foes="00000"/>
        <request index="3" response="00000" foes="00000"/>
        <request index="4" response="00000" foes="00000"/>
    </junction>
    <junction id="n3" type="priority" x="390.00" y="0.00" incLanes="works_0 works_1 works_2 works_3 works_4" intLanes="" shape="390.00,0.00 390.00,-16.00 390.00,0.00">
        <request index="0" response="00000" foes="00000"/>
        <request index="1" response="00000" foes="00000"/>
        <request index="2" response="00000" foes="00000"/>
        <request index="3" response="00000" foes="00000"/>
        <request index="4" response="00000" foes="00000"/>
    </junction>
    <junction id="n4" type="dead_end" x="600.00" y="0.00" incLanes="exit_0 exit_1 exit_2 exit_3 exit_4" intLanes="" shape="600.00,-16.00 600.00,0.00"/>

    <connection from="approach" to="bend" fromLane="0" toLane="0" dir="s" state="M"/>
    <connection from="approach" to="bend" fromLane="1" toLane="1" dir="s" state="M"/>
    <connection from="approach" to="bend" fromLane="2" toLane="2" dir="s" state="M"/>
    <connection from="approach" to="bend" fromLane="3" toLane="3" dir="s" state="M"/>
    <connection from="approach" to="bend" fromLane="4" toLane="4" dir="s" state="M"/>
    <connection from="bend" to="works" fromLane="0" toLane="0" dir="s" state="M"/>
    <connection from="bend" to="works" fromLane="1" toLane="1" dir="s" state="M"/>
    <connection from="bend" to="works" fromLane="2" toLane="2" dir="s" state="M"/>
    <connection from="bend" to="works" fromLane="3" toLane="3" dir="s" state="M"/>
    <connection from="bend" to="works" fromLane="4" toLane="4" dir="s" state="M"/>
    <connection from="works" to="exit" fromLane="0" toLane="0" dir="s" state="M"/>
    <connection from="works" to="exit" fromLane="1" toLane="1" dir="s" state="M"/>
    <connection from="works" to="exit" fromLane="2" toLane="2" dir="s" state="M"/>
    <connection from="works" to="exit" fromLane="3" toLane="3" dir="s" state="M"/>
    <connection from="works" to="exit" fromLane="4" toLane="4" dir="s" state="M"/>

</net>
