<?xml version="1.0" encoding="UTF-8"?>
<!-- Hand-made in the shape of SUMO 1.28's tripinfo output (taxi device, write-unfinished): p0 and p2
     delivered by t0 (shared), p1 delivered by t1, p3 picked up but not delivered, p4 never picked up,
     p5 had a cancelled ride (vehicle NULL) before the one that served it. -->
<tripinfos xmlns:xsi="http://www.w3.org/2001/XMLSchema-instance" xsi:noNamespaceSchemaLocation="http://sumo.dlr.de/xsd/tripinfo_file.xsd">
    <personinfo id="p0" depart="10.00" type="DEFAULT_PEDTYPE" speedFactor="1.00" duration="150.00" waitingTime="40.00" timeLoss="5.00" traveltime="110.00">
        <ride waitingTime="40.00" vehicle="t0" depart="50.00" arrival="160.00" arrivalPos="75.00" duration="110.00" routeLength="900.00" timeLoss="5.00"/>
    </personinfo>
    <personinfo id="p1" depart="20.00" type="DEFAULT_PEDTYPE" speedFactor="1.00" duration="100.00" waitingTime="30.00" timeLoss="2.00" traveltime="70.00">
        <ride waitingTime="30.00" vehicle="t1" depart="50.00" arrival="120.00" arrivalPos="20.00" duration="70.00" routeLength="600.00" timeLoss="2.00"/>
    </personinfo>
    <personinfo id="p2" depart="30.00" type="DEFAULT_PEDTYPE" speedFactor="1.00" duration="110.00" waitingTime="50.00" timeLoss="1.00" traveltime="60.00">
        <ride waitingTime="50.00" vehicle="t0" depart="80.00" arrival="140.00" arrivalPos="10.00" duration="60.00" routeLength="500.00" timeLoss="1.00"/>
    </personinfo>
    <personinfo id="p3" depart="40.00" type="DEFAULT_PEDTYPE" speedFactor="1.00" duration="-1" waitingTime="60.00" timeLoss="-1" traveltime="-1">
        <ride waitingTime="60.00" vehicle="t1" depart="100.00" arrival="-1" arrivalPos="-1" duration="-1" routeLength="-1" timeLoss="-1"/>
    </personinfo>
    <personinfo id="p4" depart="150.00" type="DEFAULT_PEDTYPE" speedFactor="1.00" duration="-1" waitingTime="50.00" timeLoss="-1" traveltime="-1">
        <ride waitingTime="50.00" vehicle="NULL" depart="-1" arrival="-1" arrivalPos="-1" duration="-1" routeLength="-1" timeLoss="-1"/>
    </personinfo>
    <personinfo id="p5" depart="155.00" type="DEFAULT_PEDTYPE" speedFactor="1.00" duration="115.00" waitingTime="25.00" timeLoss="3.00" traveltime="90.00">
        <ride waitingTime="15.00" vehicle="NULL" depart="-1" arrival="170.00" arrivalPos="70.00" duration="15.00" routeLength="-1.00" timeLoss="-0.00"/>
        <ride waitingTime="10.00" vehicle="t1" depart="180.00" arrival="270.00" arrivalPos="30.00" duration="90.00" routeLength="700.00" timeLoss="3.00"/>
    </personinfo>
    <tripinfo id="t0" depart="0.00" departLane="a_0" departPos="50.00" departSpeed="0.00" departDelay="0.00" arrival="-1.00" arrivalLane="" arrivalPos="-1.00" arrivalSpeed="-1.00" duration="200.00" routeLength="1500.00" waitingTime="0.00" waitingCount="0" stopTime="20.00" timeLoss="10.00" rerouteNo="3" devices="tripinfo_t0 routing_t0 taxi_t0" vType="taxi0" speedFactor="1.00" vaporized="">
        <taxi customers="2" occupiedDistance="1000.00" occupiedTime="110.00"/>
    </tripinfo>
    <tripinfo id="t1" depart="0.00" departLane="b_0" departPos="50.00" departSpeed="0.00" departDelay="0.00" arrival="-1.00" arrivalLane="" arrivalPos="-1.00" arrivalSpeed="-1.00" duration="200.00" routeLength="1800.50" waitingTime="0.00" waitingCount="0" stopTime="20.00" timeLoss="10.00" rerouteNo="3" devices="tripinfo_t1 routing_t1 taxi_t1" vType="taxi0" speedFactor="1.00" vaporized="">
        <taxi customers="2" occupiedDistance="1300.00" occupiedTime="160.00"/>
    </tripinfo>
</tripinfos>
